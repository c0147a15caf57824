"""``tetherjax risk FILE.toml``: probability of instability under uncertain inputs,
its margin histogram, and the smallest design input meeting a target."""

from __future__ import annotations

import argparse

_DESCRIPTION = """\
Run a risk file (TOML; its format: tetherjax risk --schema): sample the uncertain inputs, classify
every sample by the exact Routh-Hurwitz test, and print P(unstable) with its interval
(Monte Carlo: Wilson, or Clopper-Pearson with interval = "clopper-pearson"), the
stability margin λ*/λ and, with a [design] table, the smallest design input whose
upper bound of P(unstable) meets the target.  Writes
OUT/NAME.nc and PNGs (margin histogram; P against the design input).  Exit status 2,
with a one-line message, on a bad file or non-physical input.
"""

_EXAMPLE = """\
example: the Note's tether with an uncertain density gradient
  tetherjax risk risks/paper-lambda-lognormal.toml
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "risk", help="probability of instability under uncertainty, and design",
        description=_DESCRIPTION, epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", metavar="FILE.toml", nargs="?", help="risk file")
    parser.add_argument("--schema", action="store_true",
                        help="print the risk-file schema (Markdown) and exit")
    parser.add_argument("-o", "--output", default="results", metavar="DIR",
                        help="output folder (default: results)")
    parser.add_argument("--samples", type=int, default=None, metavar="N",
                        help="override the file's sample count")
    parser.add_argument("--no-plots", action="store_true", help="write no PNGs")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on the terminal (the summary is still printed)")
    parser.set_defaults(func=run)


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
                           plots=not args.no_plots, quiet=args.quiet)
    print(summary(result))
    return 0
