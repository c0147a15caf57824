"""``tetherjax verify STORE``: check a sweep store against its blocks' checksums."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="check a sweep store (--store) against the checksums of its blocks",
        description=(
            "Check every marked block of a Zarr sweep store: its chunk files must be "
            "present with the CRC-32 its marker recorded, and its marker must parse and "
            "match its digest. Exit status 0 if no block is bad (the store may still be "
            "incomplete), 1 if some are: run the same sweep again to compute them again."
        ),
    )
    parser.add_argument("store", metavar="STORE.zarr", help="the store, as given to --store")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .._sweep.store import verify_store

    if not Path(args.store).exists():
        raise FileNotFoundError(f"{args.store}: no such store (nothing exists at that path)")
    result = verify_store(args.store)
    if args.json:
        print(json.dumps({
            "store": str(result.path), "n_blocks": result.n_blocks, "good": list(result.good),
            "bad": {str(k): v for k, v in result.bad.items()}, "missing": list(result.missing),
            "stray": result.stray, "ok": result.ok, "complete": result.complete,
        }, indent=2))
    else:
        print(result.text())
    return 0 if result.ok else 1
