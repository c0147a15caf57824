"""``tetherjax paper`` (the Note reproduced) and ``tetherjax point`` (one point)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def json_safe(obj):
    """Replace NaN and infinities by None so that the output is valid JSON."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _fmt(value: float) -> str:
    return f"{value: .5e}"


def run_paper(args: argparse.Namespace) -> int:
    from .._paper.figures import plot_unstable_mode
    from .._paper.reproduction import steady_state_rows, summary_values, table1_rows

    from .._output.atomic import check_writable_folder as _writable_folder

    _writable_folder(Path(args.out), "-o/--output")  # before anything is printed
    steady = steady_state_rows()
    table = table1_rows()
    summary = summary_values()

    png = plot_unstable_mode(Path(args.out) / "paper-fig2.png")
    if args.json:
        rows = [r._asdict() | {"rel_diff": r.rel_diff} for r in steady + table]
        print(json.dumps(json_safe({"rows": rows, "summary": summary, "figure": str(png)}), indent=2))
        return 0
    print("Onoda & Watanabe, numeric example: R = 6.6e6 m, ω = 1.18e-3 1/s, Ω = 7e-5 1/s,")
    print("l0 = 1e5 m, EA/m = 20 N/kg, ρ_s C_D S/m = 2e-9 1/m (T_s with m = 500 kg)")
    _print_rows("Steady state, Eqs. (10)-(13), and the right-hand side of Eq. (21)", steady)
    print(
        f"\nCritical density gradient: exact λ* = {summary['lambda_crit']:.6e} 1/m, "
        f"Eq. (21) {summary['lambda_crit_approx']:.6e} 1/m "
        f"(Eq. (21) is {100 * summary['rel_diff']:+.2f} % off)"
    )
    _print_rows("Table 1: eigenvalues (1/s) and eigenvector x, z (|x|²+|z|² = 1, x real)", table)
    bad = [r for r in steady + table if not r.reproduced]
    print(f"\n{len(steady) + len(table) - len(bad)} of {len(steady) + len(table)} printed values "
          "reproduced within their printed digits.")
    for r in bad:
        print(f"  ✗ {r.quantity}: {r.note}")
    print(f"\nFig. 2 (unstable mode in the (z, x) plane) written to {png}")
    return 0


def _print_rows(title: str, rows) -> None:
    print(f"\n{title}")
    print(f"  {'quantity':<34} {'computed':>13} {'printed':>12} {'rel. diff':>10}")
    for r in rows:
        mark = "✓" if r.reproduced else "✗"
        print(f"{mark} {r.quantity:<34} {_fmt(r.computed):>13} {r.printed:>12.3e} {r.rel_diff:>+10.2e}")


def run_point(args: argparse.Namespace) -> int:
    import numpy as np

    from .main import params_from_args
    from .._equilibrium.steady_state import MAX_TETHER_TO_RADIUS, equilibrium
    from .._spectrum.quartic import eigenvalues
    from .._stability.routh_hurwitz import is_stable, lambda_crit, lambda_crit_approx

    import jax

    p = params_from_args(args)

    @jax.jit
    def report(q):  # one compilation for the whole report: the CLI's cold start
        return equilibrium(q), eigenvalues(q), is_stable(q), lambda_crit(q), lambda_crit_approx(q)

    eq, vals, stable, lam_star, lam_approx = report(p)
    vals = np.asarray(vals)
    growth = float(vals.real.max())
    result = {
        "params": p.as_dict(),
        "steady_state": {
            "X": float(eq.X), "Z": float(eq.Z), "l": float(eq.l),
            "tension_m": float(eq.tension_m), "strain": float(eq.strain),
        },
        "eigenvalues": [[float(v.real), float(v.imag)] for v in vals],
        "growth_rate": growth,
        "stable": bool(stable),
        "lambda_crit": float(lam_star),
        "lambda_crit_approx": float(lam_approx),
        "assumptions": {
            "l_over_radius": float(eq.l) / float(p.radius),
            "max_l_over_radius": MAX_TETHER_TO_RADIUS,
            "hold": bool(float(eq.l) / float(p.radius) <= MAX_TETHER_TO_RADIUS),
        },
    }
    if args.json:
        print(json.dumps(json_safe(result), indent=2))
        return 0
    from .._model.params import UNITS

    print("Parameters: " + ", ".join(f"{k} = {v:g} {UNITS[k]}" for k, v in result["params"].items()))
    s = result["steady_state"]
    print(f"Steady state: X_s = {s['X']:.6g} m, Z_s = {s['Z']:.6g} m, l_s = {s['l']:.7g} m, "
          f"T_s/m = {s['tension_m']:.6g} N/kg, ε = {s['strain']:.6g}")
    print("Eigenvalues (1/s):")
    for v in vals:
        print(f"  {v.real: .6e} {v.imag:+.6e}i")
    verdict = "STABLE" if result["stable"] else "UNSTABLE"
    a = result["assumptions"]
    if not a["hold"]:
        verdict += " of the equations, but OUTSIDE THE MODEL (see below)"
    print(f"Growth rate: {growth:.6e} 1/s -> {verdict} (exact Routh-Hurwitz)")
    print(f"Critical λ: exact λ* = {result['lambda_crit']:.6e} 1/m, "
          f"Eq. (21) {result['lambda_crit_approx']:.6e} 1/m (λ = {float(p.lam):.6e})")
    state = "holds" if a["hold"] else (
        "VIOLATED: the Note linearises gravity in X/R, Z/R (Eq. (9)); "
        "the equations no longer describe this system"
    )
    print(f"Model assumption: l_s/R = {a['l_over_radius']:.3g} "
          f"{'<=' if a['hold'] else '>'} {a['max_l_over_radius']:g}, {state}")
    return 0
