"""``tetherjax verify STORE``: check a sweep store against its blocks' checksums and
its manifest (metadata, attributes, consolidated metadata, coordinate chunks)."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="check a sweep store (--store) against the checksums of its blocks and its manifest",
        description=(
            "Check every marked block of a Zarr sweep store: its chunk files must be "
            "present with the CRC-32 its marker recorded, and its marker must parse and "
            "match its digest. Check the store against the manifest written when it was "
            "created: every metadata document (.zarray, .zattrs, .zgroup, the consolidated "
            ".zmetadata) property by property, every coordinate chunk by its SHA-256; each "
            "difference is named (document, array, property or chunk). Exit status 0 if no "
            "block is bad and nothing differs (the store may still be incomplete), 1 "
            "otherwise: run the same sweep again to compute bad blocks again; a store whose "
            "metadata or coordinates differ is refused by a resumed sweep: remove it."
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
            "stray": result.stray, "changed": list(result.changed), "manifest": result.manifest,
            "ok": result.ok, "complete": result.complete,
        }, indent=2))
    else:
        print(result.text())
    return 0 if result.ok else 1
