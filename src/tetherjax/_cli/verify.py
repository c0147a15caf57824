"""``tetherjax verify STORE``: check a sweep store against its blocks' checksums and
its manifest (metadata, attributes, consolidated metadata, coordinate chunks)."""

from __future__ import annotations

import argparse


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
