"""``tetherjax boundary``: the exact stability boundary in one parameter, and its
gradient with respect to every other one (implicit function theorem)."""

from __future__ import annotations

import argparse
import json
import math

from .._output.units import unit_ratio
from .main import CLIError

MAX_SAMPLES = 10**6
"""Most ``--samples`` the command takes (a second or two); more is refused at once
rather than run for minutes without a word (10^8 samples take 2 min 40 s)."""


def run(args: argparse.Namespace) -> int:
    import jax
    import jax.numpy as jnp

    from .._boundary.search import boundary_value, find_boundary
    from .._model.params import FIELDS, LONG_NAMES, PAPER, UNITS, Params
    from .._stability.routh_hurwitz import lambda_crit_approx

    name = args.solve_for
    lo, hi = float(args.lo), float(args.hi)
    if args.samples < 2:
        raise CLIError(f"--samples = {args.samples} must be at least 2")
    if args.samples > MAX_SAMPLES:
        raise CLIError(
            f"--samples = {args.samples:,} is above the limit of {MAX_SAMPLES:,} (the count "
            "takes about 2 µs per sample, and one sample per cell already resolves folds "
            "1e-6 of the bracket wide); use tetherjax.find_boundary from Python for more"
        )
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise CLIError(f"bad bracket for {name}: need finite --lo < --hi, got {lo!r}, {hi!r}")
    others = {f: float(getattr(args, f, PAPER[f])) for f in FIELDS if f != name}
    # Array fields skip the scalar validation of Params: the value of `name` is not
    # given, and the bracket solve reports a non-physical point with its reason.
    p = Params(**{f: jnp.float64(others.get(f, lo)) for f in FIELDS})
    value = boundary_value(p, name, lo, hi, samples=args.samples)
    stable_below = bool(find_boundary(p, name, lo, hi, samples=args.samples).stable_below)
    grad = jax.grad(lambda q: find_boundary(q, name, lo, hi, samples=args.samples).value)(p)
    gradient = {f: float(getattr(grad, f)) for f in FIELDS if f != name}
    elasticity = {
        f: (g * others[f] / value if value != 0 else math.nan) for f, g in gradient.items()
    }
    unit = UNITS[name]
    side = "below" if stable_below else "above"
    approx = None
    if name == "lam":
        approx = float(lambda_crit_approx(p))

    # Hopf criticality at the boundary (issue 13): is the onset past it benign?
    from .._criticality.hopf import criticality

    crit = jax.device_get(criticality(p, name, lo, hi, samples=args.samples))
    crit_ok = int(crit.flag) == 0
    l1 = float(crit.l1) if crit_ok else None
    supercritical = bool(crit.supercritical) if crit_ok else None

    if args.json:
        out = {
            "solve_for": name,
            "value": value,
            "unit": unit,
            "bracket": [lo, hi],
            "stable_side": side,
            "params": others,
            "gradient": gradient,
            "gradient_units": {f: unit_ratio(unit, UNITS[f]) for f in gradient},
            "elasticity": elasticity,
            "l1": l1,
            "supercritical": supercritical,
            "criticality": {
                "l1_units": "1/m^2",
                "omega": float(crit.omega) if crit_ok else None,
                "transversality": float(crit.transversality) if crit_ok else None,
                "cycle_side": ("above" if float(crit.cycle_side) > 0 else "below") if crit_ok else None,
                "amplitude_coefficient": [float(v) for v in crit.amplitude_coefficient] if crit_ok else None,
                "amplitude_units": f"(m, m, m/s, m/s) per sqrt({unit})",
            },
        }
        if approx is not None:
            out["eq21_approximation"] = approx
        print(json.dumps(out, indent=2))
        return 0

    print(f"stability boundary in {name} ({LONG_NAMES[name]}), searched in [{lo:g}, {hi:g}] {unit}")
    other_side = "above" if stable_below else "below"
    print(f"  {name}* = {value:.12g} {unit}   (stable {side}, unstable {other_side})")
    if approx is not None:
        rel = (approx - value) / value
        print(f"  Eq. (21) approximation: {approx:.6g} {unit} ({rel:+.2%} from the exact value)")
    if crit_ok:
        kind = "supercritical (benign: a small stable cycle past it)" if supercritical else (
            "subcritical (dangerous: no small cycle past it)")
        print(f"  Hopf criticality: l1 = {l1:.4e} 1/m², {kind}")
    print("other parameters: " + ", ".join(f"{f} = {v:g} {UNITS[f]}" for f, v in others.items()))
    print(f"gradient of {name}* by the implicit function theorem:")
    title = f"d {name}*/d field"
    width = max(16, len(title))
    print(f"  {'field':<12} {'value':>12} {title:>{width}}  {'unit':<22} d ln/d ln")
    for f, g in gradient.items():
        print(
            f"  {f:<12} {others[f]:>12.6g} {g:>{width}.9g}  {unit_ratio(unit, UNITS[f]):<22} "
            f"{elasticity[f]:.6g}"
        )
    return 0
