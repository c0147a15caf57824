"""``tetherjax model-boundary``: the stability boundary of any tetherjax.Model (named
``package.module:attribute``) in one of its parameters, its kind (hopf or fold) and
its gradient with respect to every other parameter (implicit function theorem)."""

from __future__ import annotations

import argparse
import json

from .._output.units import unit_ratio, with_unit
from .main import CLIError
from .model_args import model_range

def run(args: argparse.Namespace) -> int:
    import jax

    from .._boundary.search import BoundaryFlag
    from .._output.progress import Progress

    model, name, values, lo, hi = model_range(args, "--solve-for", args.solve_for, "bracket")
    p = model.params(**{**values, name: lo})  # scalar check (ParameterError -> exit 2)
    progress = Progress(f"model-boundary {model.name}", quiet=args.quiet or args.json)
    with progress.stage(f"solving for {name} in [{lo:g}, {hi:g}] (compiling first)"):
        result = jax.device_get(model.find_boundary(p, name, lo, hi, samples=args.samples))
    flag = BoundaryFlag(int(result.flag))
    if flag != BoundaryFlag.OK:
        raise CLIError(f"no usable boundary for {name} in "
                       f"{with_unit(f'[{lo:g}, {hi:g}]', model.units[name])}: "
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
    unit = model.units[name]
    print(f"{model.name}: stability boundary in {name}, searched in "
          + with_unit(f"[{lo:g}, {hi:g}]", unit))
    print(f"  {name}* = {with_unit(f'{value:.12g}', unit)}   ({result.kind_name}; stable {side})")
    print(f"gradient of {name}* by the implicit function theorem:")
    for n, g in gradient.items():
        print(f"  {n:<12} {with_unit(f'{others[n]:.6g}', model.units[n]):>16}  "
              f"d {name}*/d {n} = {with_unit(f'{g:.9g}', unit_ratio(unit, model.units[n]))}")
    return 0
