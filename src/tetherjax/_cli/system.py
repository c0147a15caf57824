"""``tetherjax system``: hardware and an atmosphere on the command line -> the operating
point, the Note's groups, stability, λ*, the margin λ*/λ and the critical EA and tether
diameter.  Uses the host (pymsis) reference path: one point, every digit of the model."""

from __future__ import annotations

import argparse
import json
import math

# flag: (System input, help); units are SI, the defaults the Note's hardware.
_HARDWARE = (
    ("altitude", "main-satellite altitude above the equatorial radius (m; default: the "
     "Note's R = 6.6e6 m)"),
    ("radius", "main-satellite orbit radius R (m), instead of --altitude"),
    ("mass", "subsatellite mass m (kg; default 500)"),
    ("cd", "drag coefficient C_D (default 2.2)"),
    ("area", "total drag area S (m²), instead of --body-area + tether diameter × drag length"),
    ("body_area", "subsatellite projected area (m²; default 2)"),
    ("tether_diameter", "tether diameter (m; default 1.2e-3)"),
    ("drag_length", "lumped tether drag length (m; default 6667)"),
    ("l0", "unstretched tether length l0 (m; default 1e5)"),
    ("ea", "tether axial stiffness EA (N), instead of --youngs-modulus"),
    ("youngs_modulus", "tether Young's modulus E (Pa; default 8.84e9, the Note's 1e4 N at 1.2 mm)"),
    ("min_altitude", "lowest accepted subsatellite altitude (m; default 80e3)"),
)
_ACTIVITY = ("f107", "f107a", "ap")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "system",
        help="a physical system in an atmosphere: operating point, stability, critical EA",
        description=(
            "Solve the operating point of a physical tethered system (the subsatellite's "
            "own altitude, ρ_s and λ = -d ln ρ/dh there, from NRLMSIS 2.1 or an exponential "
            "atmosphere), and report the Note's groups, stability, λ*, the margin λ*/λ and "
            "the critical EA and tether diameter (operating point re-solved). SI units; "
            "inputs not given are the Note's hardware."
        ),
    )
    hw = parser.add_argument_group("hardware (SI; default: the Note's)")
    for name, text in _HARDWARE:
        hw.add_argument("--" + name.replace("_", "-"), dest=name, type=float, default=None,
                        metavar="VALUE", help=text)
    atm = parser.add_argument_group("atmosphere")
    atm.add_argument("--atmosphere", choices=("msis", "exponential"), default="msis",
                     help="NRLMSIS 2.1 through pymsis (default) or the Note's exponential model")
    atm.add_argument("--preset", choices=("solar-min", "moderate", "solar-max"), default=None,
                     help="solar-activity level (default: moderate unless --f107 etc.)")
    for name, text in (("f107", "daily F10.7 (sfu)"), ("f107a", "81-day mean F10.7 (sfu)"),
                       ("ap", "daily Ap")):
        atm.add_argument("--" + name, dest=name, type=float, default=None, metavar="VALUE",
                         help=text)
    atm.add_argument("--orbit-average", action="store_true",
                     help="average NRLMSIS over local time (24 longitudes)")
    atm.add_argument("--date", default=None, help="UTC epoch, ISO 8601 (default 2000-03-20T12:00:00)")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.set_defaults(func=run)


def _atmosphere(args):
    from .._physics.atmosphere import ExponentialAtmosphere
    from .._physics.msis import MSISAtmosphere

    given = {k: getattr(args, k) for k in _ACTIVITY if getattr(args, k) is not None}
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

    inputs = {name: getattr(args, name) for name, _ in _HARDWARE if getattr(args, name) is not None}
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
        f"  λ* = {r['lambda_crit']:.6g} 1/m exact (Eq. (21): {r['lambda_crit_approx']:.6g}); "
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
