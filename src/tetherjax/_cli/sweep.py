"""``tetherjax sweep FILE.toml``: run a sweep file, write NAME.nc and NAME.png (or a
resumable Zarr store with ``--store``); ``--dry-run`` sizes it without computing it."""

from __future__ import annotations

import argparse


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="run a sweep file (TOML): NetCDF results and a stability map",
        description=(
            "Evaluate the stability of the Note's model over the parameter grid of a sweep "
            "file (its format: tetherjax sweep --schema) and write DIR/NAME.nc (NetCDF, readable with "
            "xarray.open_dataset) and DIR/NAME.png (the map)."
        ),
    )
    parser.add_argument(
        "file", metavar="FILE.toml", nargs="?", help="sweep file, e.g. sweeps/paper-lambda-ea.toml"
    )
    parser.add_argument("--schema", action="store_true",
                        help="print the sweep-file schema (Markdown) and exit")
    parser.add_argument(
        "-o", "--output", dest="out_dir", default="results", metavar="DIR",
        help="output folder for NAME.nc and NAME.png (default: results/); existing files "
        "of the same name are replaced (atomically, once the new ones are complete; a "
        "symbolic link there is replaced itself, its target untouched) and the summary says so",
    )
    parser.add_argument("--out-dir", dest="out_dir", help=argparse.SUPPRESS)  # old spelling
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    parser.add_argument(
        "--chunk-size",
        type=_positive_int,
        default=None,
        metavar="N",
        help="grid points per chunk (bounds memory; results do not depend on it)",
    )
    parser.add_argument(
        "--store",
        metavar="PATH.zarr",
        default=None,
        help=(
            "write the results block by block to this Zarr store (xarray.open_zarr reads "
            "it) instead of NAME.nc; run the same command again to resume a killed run"
        ),
    )
    parser.add_argument(
        "--devices",
        type=_positive_int,
        default=None,
        metavar="N",
        help="use the first N local JAX devices (default: all, e.g. every GPU)",
    )
    parser.add_argument(
        "--distributed",
        action="store_true",
        help=(
            "join a multi-host run: jax.distributed.initialize() (detects SLURM; else set "
            "JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID); needs --store "
            "on a shared file system"
        ),
    )
    parser.add_argument(
        "--distributed-timeout",
        type=float,
        default=None,
        metavar="S",
        help=(
            "with --distributed: seconds to wait for the other processes to join, and "
            "for a silent peer before it counts as lost (default 120, or "
            "$TETHERJAX_DISTRIBUTED_TIMEOUT); a missing or lost peer ends this process "
            "with one line, and the store resumes"
        ),
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help=(
            "print the grid size, chunking, devices and estimated memory and time "
            "(from a short timed probe) without computing the sweep"
        ),
    )
    parser.add_argument(
        "--allow-import",
        action="store_true",
        help=(
            "let the file's model = \"package.module:attribute\" import that module (runs "
            "its code); without it a file may name only registered models (tetherjax.models "
            "entry points, e.g. reel)"
        ),
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .._sweep.file import SweepFileError, load_sweep_file, run_sweep_file, summary

    if args.schema:
        from .._output.schema import schema_text

        print(schema_text("sweep"))
        return 0
    if args.file is None:
        raise SweepFileError("the sweep file FILE.toml is missing (or use --schema)")

    if args.distributed:
        import os

        from .._sweep.sharding import CHILD_ENV, distributed_timeout, initialize_distributed, supervise

        if args.store is None:
            raise SweepFileError("--distributed needs --store PATH.zarr on a shared file system")
        timeout = distributed_timeout(args.distributed_timeout)
        if os.environ.get(CHILD_ENV) != "1":  # JAX aborts on a lost peer: run it in a child
            return supervise("sweep", args.argv, args.store, timeout)
        initialize_distributed(timeout)
    if args.dry_run:
        from .._sweep.store import dry_run

        spec = load_sweep_file(args.file, allow_import=args.allow_import)
        plan = dry_run(
            spec.axes,
            spec.fixed,
            spec.quantities,
            chunk_size=args.chunk_size,
            store=args.store,
            devices=args.devices,
            inputs=spec.inputs,
        )
        print(f"{spec.name} (dry run, nothing computed beyond the probe)")
        print(plan.text())
        return 0
    result = run_sweep_file(
        args.file,
        args.out_dir,
        quiet=args.quiet,
        chunk_size=args.chunk_size,
        store=args.store,
        devices=args.devices,
        allow_import=args.allow_import,
    )
    if not args.quiet:
        print(summary(result))
    return 0
