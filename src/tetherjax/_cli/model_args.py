"""What the commands on a user's model (``model-boundary``, ``continue``) read from
their arguments: the model, the parameter they run over, the other parameters'
values (``--set``) and the range (``--lo``, ``--hi``), each refused in one line."""

from __future__ import annotations

import argparse
import math

from .main import CLIError


def model_range(args: argparse.Namespace, flag: str, name: str, what: str):
    """(model, name, {other: value}, lo, hi) from ``--model``, ``flag`` (= ``name``),
    ``--set`` and ``--lo``/``--hi``; ``what`` names the range in the message."""
    from .._sweep.model_file import resolve_model

    try:
        model = resolve_model(args.model)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if name not in model.names:
        raise CLIError(f"{flag} {name!r} is not a parameter of {model.name!r}; parameters are {', '.join(model.names)}")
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
        raise CLIError(f"bad {what} for {name}: need finite --lo < --hi, got {lo!r}, {hi!r}")
    return model, name, values, lo, hi
