"""``tetherjax risk FILE.toml``: probability of instability under uncertain inputs,
its margin histogram, and the smallest design input meeting a target."""

from __future__ import annotations

import argparse

def run(args: argparse.Namespace) -> int:
    from .._risk.file import run_risk_file, summary

    if args.schema:
        from .._output.schema import schema_text

        print(schema_text("risk"))
        return 0
    if args.file is None:
        raise ValueError("the risk file FILE.toml is missing (or use --schema)")

    if args.samples is not None and args.samples < 1:
        raise ValueError(f"--samples = {args.samples} must be a positive integer")
    result = run_risk_file(args.file, args.output, samples=args.samples,
                           plots=not args.no_plots, quiet=args.quiet, client=args.scheduler)
    print(summary(result))
    return 0
