"""``tetherjax system``: hardware and an atmosphere on the command line -> the operating
point, the Note's groups, stability, λ*, the margin λ*/λ and the critical EA and tether
diameter.  Uses the host (pymsis) reference path: one point, every digit of the model."""

from __future__ import annotations

import argparse
import json
import math

from tetherjax_cli.parser import SYSTEM_ACTIVITY, SYSTEM_HARDWARE


def _atmosphere(args):
    from .._physics.atmosphere import ExponentialAtmosphere
    from .._physics.msis import MSISAtmosphere

    given = {k: getattr(args, k) for k in SYSTEM_ACTIVITY if getattr(args, k) is not None}
    if args.atmosphere == "exponential":
        if given or args.preset or args.orbit_average or args.date:
            raise ValueError("--preset, --f107, --f107a, --ap, --orbit-average and --date are "
                             "for --atmosphere msis")
        return ExponentialAtmosphere.note()
    kw = dict(given, orbit_average=args.orbit_average)
    if args.date:
        kw["date"] = args.date
    if args.preset:
        return MSISAtmosphere.from_preset(args.preset, **kw)
    return MSISAtmosphere(**kw)


def evaluate(args) -> dict:
    """The report's numbers (SI)."""
    import numpy as np

    from .._physics.critical import critical_input
    from .._physics.operating_point import operating_point, params_from_system
    from .._physics.system import System
    from .._spectrum.quartic import least_stable_mode
    from .._stability.routh_hurwitz import is_stable, lambda_crit, lambda_crit_approx

    inputs = {name: getattr(args, name) for name, _ in SYSTEM_HARDWARE if getattr(args, name) is not None}
    atmosphere = _atmosphere(args)
    system = System.note(**inputs)  # one-line ParameterError on non-physical input
    p = params_from_system(system, atmosphere)  # one-line ParameterError without a steady state
    op = operating_point(system, atmosphere)
    mode = least_stable_mode(p)
    lam_star = float(lambda_crit(p))
    out = {
        "inputs": {**system.describe(), "altitude": float(system.altitude)},
        "atmosphere": atmosphere.describe(),
        "operating_point": {"sub_altitude": float(op.sub_altitude),
                            "density": float(op.density), "lam": p.lam},
        "groups": {f: getattr(p, f) for f in ("lam", "ea_m", "rho_cds_m", "radius", "omega",
                                               "omega_earth", "l0")},
        "stable": bool(is_stable(p)),
        "growth_rate": float(mode.growth_rate),
        "frequency": float(mode.frequency),
        "lambda_crit": lam_star,
        "lambda_crit_approx": float(lambda_crit_approx(p)),
        "margin": lam_star / p.lam,
    }

    def crit(name, make, lo, hi):
        c = critical_input(make, atmosphere, lo, hi, rtol=1e-8)
        value = float(np.asarray(c.value))
        return None if math.isnan(value) else {
            "value": value, "stable_above": bool(np.asarray(c.stable_above))}

    base = {k: v for k, v in inputs.items()}
    no_modulus = {k: v for k, v in base.items() if k != "youngs_modulus"}
    out["critical_ea"] = crit("ea", lambda v: System.note(**no_modulus, ea=v), 1e1, 1e9)
    if out["critical_ea"]:
        out["critical_ea"]["ea_m"] = out["critical_ea"]["value"] / float(system.mass)
    uses_diameter = ("ea" not in base) or ("area" not in base)
    out["critical_tether_diameter"] = None
    if uses_diameter:
        out["critical_tether_diameter"] = crit(
            "tether_diameter", lambda d: System.note(**{**base, "tether_diameter": d}), 1e-5, 1e-1)
    return out


def _text(r: dict) -> str:
    op, g = r["operating_point"], r["groups"]
    lines = [
        f"main satellite at {r['inputs']['altitude'] / 1e3:.6g} km "
        f"(R = {g['radius']:.7g} m, ω = {g['omega']:.6g} 1/s), {r['atmosphere']['atmosphere']}",
        f"  operating point: subsatellite at {op['sub_altitude'] / 1e3:.6g} km, "
        f"ρ_s = {op['density']:.5g} kg/m³, λ = {op['lam']:.5g} 1/m",
        f"  the Note's groups: EA/m = {g['ea_m']:.6g} N/kg, ρ_s C_D S/m = {g['rho_cds_m']:.5g} 1/m, "
        f"Ω = {g['omega_earth']:.6g} 1/s, l0 = {g['l0']:.6g} m",
        f"  {'STABLE' if r['stable'] else 'UNSTABLE'}: growth rate {r['growth_rate']:.5g} 1/s"
        + (f" (e-folds in {1 / r['growth_rate'] / 3600:.3g} h)" if r["growth_rate"] > 0 else "")
        + f", frequency {r['frequency']:.5g} rad/s",
        f"  λ* = {r['lambda_crit']:.6g} 1/m exact (Eq. (21): {r['lambda_crit_approx']:.6g} 1/m); "
        f"margin λ*/λ = {r['margin']:.4g} (> 1: stable)",
    ]
    ea = r["critical_ea"]
    if ea:
        side = "above" if ea["stable_above"] else "below"
        lines.append(f"  critical EA = {ea['value']:.6g} N (EA/m = {ea['ea_m']:.5g} N/kg; stable "
                     f"{side}), operating point re-solved")
    else:
        lines.append("  critical EA: no stability boundary in [10, 1e9] N")
    d = r["critical_tether_diameter"]
    if d:
        side = "above" if d["stable_above"] else "below"
        lines.append(f"  critical tether diameter = {d['value'] * 1e3:.5g} mm (stable {side}; "
                     "stiffness and drag of the tether both counted)")
    else:
        lines.append("  critical tether diameter: none in [0.01, 100] mm (or the tether "
                     "diameter is not an input: --ea and --area both given)")
    return "\n".join(line for line in lines if line)


def run(args: argparse.Namespace) -> int:
    result = evaluate(args)
    print(json.dumps(result, indent=2) if args.json else _text(result))
    return 0
