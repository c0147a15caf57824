"""``tetherjax sweep FILE.toml``: run a sweep file, write NAME.nc and NAME.png (or a
resumable Zarr store with ``--store``); ``--dry-run`` sizes it without computing it."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from .._sweep.file import SweepFileError, load_sweep_file, run_sweep_file, summary

    if args.schema:
        from .._output.schema import schema_text

        print(schema_text("sweep"))
        return 0
    if args.file is None:
        raise SweepFileError("the sweep file FILE.toml is missing (or use --schema)")

    if args.scheduler is not None:
        if args.store is None:
            raise SweepFileError("--scheduler needs --store PATH.zarr on a file system every "
                                 "Dask worker shares: each block task writes its results there")
        if args.distributed:
            raise SweepFileError("--scheduler (Dask) and --distributed (jax.distributed) "
                                 "exclude each other: give one")
        if args.dry_run:
            raise SweepFileError("--dry-run sizes a sweep on this machine; drop --scheduler")
        from .._cluster.client import check_client

        check_client(args.scheduler)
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
        from pathlib import Path

        from .._sweep.file import _read, _sweep_kind
        from .._sweep.store import dry_run

        if _sweep_kind(_read(Path(args.file))[1]) is not None:
            raise SweepFileError(f"{args.file}: --dry-run sizes sweeps of the Note's groups; "
                                 "this is a model sweep (its blocks run one at a time: give "
                                 "--chunk-size to bound their memory)")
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
        client=args.scheduler,
    )
    if not args.quiet:
        print(summary(result))
    return 0
