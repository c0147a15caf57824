"""``tetherjax model-boundary``: the stability boundary of any tetherjax.Model (named
``package.module:attribute``) in one of its parameters, its kind (hopf or fold) and
its gradient with respect to every other parameter (implicit function theorem)."""

from __future__ import annotations

import argparse
import json
import math

from .main import CLIError

_EXAMPLE = """\
example: the smallest reel damping gain that stabilises the Note's unstable case
  tetherjax model-boundary --model tetherjax.models:reel --solve-for k_v --lo 1 --hi 1000 --set lam=1.5e-4
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "model-boundary",
        help="stability boundary of a user's tetherjax.Model in one parameter, with its gradient",
        description=__doc__.split("\n\n")[0].replace("``", ""),
        epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--model", required=True, metavar="MODULE:ATTR",
                        help="the model, e.g. tetherjax.models:reel or mypackage.models:lorenz")  # fmt: skip
    parser.add_argument("--solve-for", required=True, metavar="NAME", help="the parameter to solve for")
    parser.add_argument("--lo", type=float, required=True, metavar="A", help="lower end of the bracket")
    parser.add_argument("--hi", type=float, required=True, metavar="B", help="upper end of the bracket")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="another parameter's value (repeatable; default: the model's)")  # fmt: skip
    parser.add_argument("--samples", type=int, default=33, metavar="N",
                        help="grid points on which crossings are counted (default 33)")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress on the terminal")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import jax

    from .._boundary.search import BoundaryFlag
    from .._output.progress import Progress
    from .._sweep.model_file import resolve_model

    try:
        model = resolve_model(args.model)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    name = args.solve_for
    if name not in model.names:
        raise CLIError(f"--solve-for {name!r} is not a parameter of {model.name!r}; parameters are {', '.join(model.names)}")
    values = {}
    for item in args.set:
        key, sep, text = item.partition("=")
        if not sep or key not in model.names:
            raise CLIError(f"--set {item!r}: need NAME=VALUE with NAME one of {', '.join(model.names)}")
        try:
            values[key] = float(text)
        except ValueError:
            raise CLIError(f"--set {item!r}: {text!r} is not a number") from None
    lo, hi = float(args.lo), float(args.hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise CLIError(f"bad bracket for {name}: need finite --lo < --hi, got {lo!r}, {hi!r}")
    p = model.params(**{**values, name: lo})  # scalar check (ParameterError -> exit 2)
    progress = Progress(f"model-boundary {model.name}", quiet=args.quiet or args.json)
    with progress.stage(f"solving for {name} in [{lo:g}, {hi:g}] (compiling first)"):
        result = jax.device_get(model.find_boundary(p, name, lo, hi, samples=args.samples))
    flag = BoundaryFlag(int(result.flag))
    if flag != BoundaryFlag.OK:
        raise CLIError(f"no usable boundary for {name} in [{lo:g}, {hi:g}] {model.units[name]}: "
                       f"{flag.name.lower().replace('_', ' ')} ({int(result.crossings)} crossings seen)")  # fmt: skip
    value = float(result.value)
    with progress.stage(f"the gradient of {name}* (implicit function theorem; compiling first)"):
        grad = jax.grad(lambda q: model.find_boundary(q, name, lo, hi, samples=args.samples).value)(p)
    gradient = {n: float(grad[n]) for n in model.names if n != name}
    others = {n: float(p[n]) for n in model.names if n != name}
    side = "below" if bool(result.stable_below) else "above"
    if args.json:
        print(json.dumps({"model": model.name, "solve_for": name, "value": value, "unit": model.units[name],
                          "kind": result.kind_name, "stable_side": side, "params": others,
                          "gradient": gradient}, indent=2))  # fmt: skip
        return 0
    print(f"{model.name}: stability boundary in {name}, searched in [{lo:g}, {hi:g}] {model.units[name]}")
    print(f"  {name}* = {value:.12g} {model.units[name]}   ({result.kind_name}; stable {side})")
    print(f"gradient of {name}* by the implicit function theorem:")
    for n, g in gradient.items():
        print(f"  {n:<12} {others[n]:>12.6g}  d {name}*/d {n} = {g:.9g}")
    return 0
