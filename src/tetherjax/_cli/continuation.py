"""``tetherjax continue``: the branch of steady states of any tetherjax.Model (named
``package.module:attribute``) in one parameter, through folds, with its folds and
Hopf points (pseudo-arclength continuation); writes the branch (NetCDF) and its
figure (PNG)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .._output.units import with_unit
from .main import CLIError
from .model_args import model_range


def run(args: argparse.Namespace) -> int:
    from .._continuation.equilibria import continue_equilibria
    from .._output.atomic import atomic_output, check_writable_folder, write_netcdf_atomically
    from .._output.branch_plots import plot_branch
    from .._output.progress import Progress

    model, name, values, lo, hi = model_range(args, "--parameter", args.parameter, "range")
    if args.state is not None and args.state not in model.state_names:
        raise CLIError(f"--state {args.state!r} is not a state of {model.name!r}; states are {', '.join(model.state_names)}")
    if args.max_steps < 2:
        raise CLIError(f"--max-steps {args.max_steps}: need at least 2")
    if not (0 < args.max_step <= 1):
        raise CLIError(f"--max-step {args.max_step}: need 0 < step <= 1 (a fraction of --hi − --lo)")
    p = model.params(**{**values, name: lo})  # scalar check (ParameterError -> exit 2)
    out = Path(args.output)
    check_writable_folder(out, "-o/--output")
    progress = Progress(f"continue {model.name}", quiet=args.quiet or args.json)
    with progress.stage(f"following the steady states in {name} from {lo:g} (compiling first)"):
        try:
            branch = continue_equilibria(model, p, name, lo, hi, max_steps=args.max_steps, max_step=args.max_step,
                                         step=min(0.005, args.max_step))
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    stem = f"continue-{model.name}-{name}"
    files = [out / f"{stem}.nc"]
    with progress.stage(f"writing {files[0]}" + ("" if args.no_plots else " and the figure")):
        write_netcdf_atomically(branch.to_dataset(), files[0])
        if not args.no_plots:
            files.append(out / f"{stem}.png")
            with atomic_output(files[1]) as tmp:
                plot_branch(branch, tmp, args.state)
    unit = model.units[name]
    changes = int((branch.stable[1:] != branch.stable[:-1]).sum())
    summary = {
        "model": model.name, "parameter": name, "unit": unit, "points": int(len(branch.parameter)),
        "range": [float(branch.parameter.min()), float(branch.parameter.max())], "stop": branch.stop,
        "folds": [{"value": p.parameter, "state": p.state.tolist()} for p in branch.folds],
        "hopf_points": [{"value": p.parameter, "omega": p.omega, "l1": p.l1, "state": p.state.tolist()}
                        for p in branch.hopf_points],
        "branch_points": [{"value": p.parameter, "state": p.state.tolist()} for p in branch.branch_points],
        "stability_changes": changes, "files": [str(f) for f in files],
    }  # fmt: skip
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    a, b = summary["range"]
    print(f"{model.name}: {summary['points']} steady states in {name} "
          f"{with_unit(f'[{a:.6g}, {b:.6g}]', unit)} ({branch.stop}); "
          f"stable at the start: {bool(branch.stable[0])}, {changes} change(s) of stability")  # fmt: skip
    for p in branch.folds:
        print(f"  fold at {name} = {with_unit(f'{p.parameter:.12g}', unit)}")
    for p in branch.branch_points:
        print(f"  branch point (pitchfork or transcritical) at {name} = {with_unit(f'{p.parameter:.12g}', unit)}")
    for p in branch.hopf_points:
        kind = "supercritical" if p.l1 < 0 else "subcritical" if p.l1 > 0 else "degenerate or not simple"
        print(f"  Hopf point at {name} = {with_unit(f'{p.parameter:.12g}', unit)}, ω = {p.omega:.9g} 1/time, "
              f"l1 = {p.l1:+.6g} ({kind})")
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0
