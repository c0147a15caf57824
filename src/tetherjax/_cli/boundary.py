"""``tetherjax boundary``: the exact stability boundary in one parameter, and its
gradient with respect to every other one (implicit function theorem)."""

from __future__ import annotations

import argparse
import json
import math

from .main import CLIError, add_param_args

_DESCRIPTION = """\
Solve for the value of one parameter (--solve-for) at which the system crosses the
exact stability boundary inside [--lo, --hi], all other parameters from their flags
(default: the Note's example), and print it with its derivative with respect to each
other parameter.  The flag of the parameter solved for is ignored.  Exit status 2, with
a one-line message, where the bracket holds no crossing, several, or leaves the domain
where a steady state exists.
"""

_EXAMPLE = """\
example: the smallest EA/m that keeps the Note's 115 km case stable
  tetherjax boundary --solve-for ea_m --lo 1 --hi 1e4
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    from .._boundary.search import DEFAULT_SAMPLES
    from .._model.params import FIELDS

    parser = subparsers.add_parser(
        "boundary",
        help="exact stability boundary in one parameter, with its gradient",
        description=_DESCRIPTION,
        epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--solve-for", required=True, choices=FIELDS, metavar="NAME",
        help=f"the parameter to solve for, one of: {', '.join(FIELDS)}",
    )  # fmt: skip
    parser.add_argument("--lo", type=float, required=True, metavar="A",
                        help="lower end of the bracket (unit of NAME)")  # fmt: skip
    parser.add_argument("--hi", type=float, required=True, metavar="B",
                        help="upper end of the bracket (unit of NAME)")  # fmt: skip
    parser.add_argument(
        "--samples", type=int, default=DEFAULT_SAMPLES, metavar="N",
        help=f"grid points on which crossings are counted (default {DEFAULT_SAMPLES}, "
        "at most 1,000,000)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_param_args(parser)
    parser.set_defaults(func=run)


def _unit_ratio(num: str, den: str) -> str:
    return f"({num})/({den})"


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

    if args.json:
        out = {
            "solve_for": name,
            "value": value,
            "unit": unit,
            "bracket": [lo, hi],
            "stable_side": side,
            "params": others,
            "gradient": gradient,
            "gradient_units": {f: _unit_ratio(unit, UNITS[f]) for f in gradient},
            "elasticity": elasticity,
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
    print("other parameters: " + ", ".join(f"{f} = {v:g} {UNITS[f]}" for f, v in others.items()))
    print(f"gradient of {name}* by the implicit function theorem:")
    title = f"d {name}*/d field"
    width = max(16, len(title))
    print(f"  {'field':<12} {'value':>12} {title:>{width}}  {'unit':<22} d ln/d ln")
    for f, g in gradient.items():
        print(
            f"  {f:<12} {others[f]:>12.6g} {g:>{width}.9g}  {_unit_ratio(unit, UNITS[f]):<22} "
            f"{elasticity[f]:.6g}"
        )
    return 0
