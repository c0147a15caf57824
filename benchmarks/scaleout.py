"""Scale-out benchmark: sweep throughput against the number of devices, and the time
and peak memory of a 10⁹-point sweep into a Zarr store.

    python benchmarks/scaleout.py            # devices 1, 2, 4; 10⁹ points to a store
    python benchmarks/scaleout.py --quick    # smaller grids, 10⁸ points to the store

1. Throughput against devices.  Each device count runs in a fresh subprocess with
   ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (CPU devices), which
   sweeps once to compile, then times ``repeats`` sweeps (min and median), and
   checks its result against the 1-device child's, bit for bit (``identical``).
   What this does and does not prove: forced CPU devices are *logical*; on a
   machine with 2 physical cores they share the same cores (and XLA's CPU backend
   already spreads one device's work over those cores), so more devices cannot be
   faster here and may be a little slower (more dispatches, smaller steps).  The
   run shows that the sharded path works, costs little, and gives identical
   results; speed-up needs devices with their own compute (several GPUs, or
   several hosts).
2. A 10⁹-point sweep (1000³ λ × EA/m × ρ_s C_D S/m, exact stability only) written
   to a Zarr store by a child process; its peak resident memory (VmHWM) is read
   from /proc at the end, and the store's size on disk is reported.  The bound to
   meet is 2 GiB (the results alone are 1.9 GiB of booleans uncompressed).

3. A Dask cluster (issue 24): the same store sweep in this process and on a
   ``LocalCluster`` of 1 and 2 worker processes (each pinned to its share of the
   cores, as ``client="local:N"`` does), each timed on a fresh store after a warm-up
   run (the workers keep their compiled kernel), with a check that every store is
   byte-identical to the in-process one; and the overhead per task, from a sweep of
   many tiny blocks.  On one machine the workers share its cores with each other
   (and XLA already spreads one process's work over them), so this measures the
   cost of the cluster path, not a speed-up; that needs more machines.

    python benchmarks/scaleout.py --dask-only     # section 3 alone

Results are printed and written to benchmarks/results/scaleout.csv.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import axes, vm_mib

HERE = Path(__file__).resolve().parent






# --------------------------------------------------------------------------- children


def child_throughput(shape: tuple[int, int, int], quantities: list[str] | None, repeats: int, out: str) -> None:
    import jax

    import tetherjax as tj

    ax = axes(*shape)
    tj.sweep(ax, quantities=quantities, quiet=True)  # compile
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        ds = tj.sweep(ax, quantities=quantities, quiet=True)
        times.append(time.perf_counter() - start)
    digest = {name: ds[name].values for name in ds.data_vars}
    np.savez(out, **digest)
    print(json.dumps({"devices": len(jax.local_devices()), "min_s": min(times),
                      "median_s": statistics.median(times)}))


def child_store(shape: tuple[int, int, int], path: str) -> None:
    import tetherjax as tj
    from tetherjax._sweep.store import store_status

    before = vm_mib("VmRSS")
    start = time.perf_counter()
    ds = tj.sweep(axes(*shape), quantities=["stable"], quiet=True, store=path)
    seconds = time.perf_counter() - start
    status = store_status(path)
    print(json.dumps({
        "points": status.n_points, "blocks": status.n_blocks, "complete": status.complete,
        "stable_share": status.stable / status.points_done, "seconds": seconds,
        "rss_before_mib": before, "peak_rss_mib": vm_mib("VmHWM"),
        "block_shape": ds.attrs["tetherjax_block_shape"],
    }))


def run_child(args: list[str], devices: int = 1) -> dict:
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, __file__, *args], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- Dask


def _store_bytes(path: Path) -> dict[str, bytes]:
    return {str(f.relative_to(path)): f.read_bytes() for f in sorted(path.rglob("*")) if f.is_file()}


def dask_section(tmp: Path, quick: bool, rows: list[dict]) -> None:
    from distributed import Client, LocalCluster

    import tetherjax as tj
    from tetherjax._cluster.client import TASK_THREADS, _worker_plugin

    cases = [
        ("all quantities", (96, 96, 48) if quick else (160, 160, 160), None, None),
        ("tiny blocks (overhead)", (32, 16, 8), ["stable"], 16),
    ]

    def timed(shape, quantities, chunk, client, tag):
        ax = axes(*shape)
        kw = dict(quantities=quantities, quiet=True, chunk_size=chunk, client=client)
        tj.sweep(ax, store=tmp / f"warm-{tag}.zarr", **kw)  # compiles (each worker too)
        path = tmp / f"timed-{tag}.zarr"
        start = time.perf_counter()
        tj.sweep(ax, store=path, **kw)
        return time.perf_counter() - start, path

    print("\nstore sweeps on a Dask LocalCluster (warm: each timed on a fresh store)")
    for name, shape, quantities, chunk in cases:
        points = int(np.prod(shape))
        base_s, base_path = timed(shape, quantities, chunk, None, f"{name[:4]}-here")
        reference = _store_bytes(base_path)
        blocks = tj.store_status(base_path).n_blocks
        results = [("in process", base_s, True)]
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=TASK_THREADS, processes=True,
                              dashboard_address=None) as lc, Client(lc) as client:
                client.register_plugin(_worker_plugin(workers), name="pin")
                seconds, path = timed(shape, quantities, chunk, client, f"{name[:4]}-{workers}")
            results.append((f"{workers} worker(s)", seconds, _store_bytes(path) == reference))
        for label, seconds, identical in results:
            per_task = (seconds - base_s) / blocks * 1e3
            print(f"  {name:22s} {points:>10,d} pts {blocks:>4d} blocks  {label:12s} "
                  f"{seconds:7.3f} s  {points / seconds:9.3g} pts/s  "
                  f"{'' if label == 'in process' else f'{per_task:+7.2f} ms/task over in-process  '}"
                  f"identical: {identical}  load {os.getloadavg()[0]:.2f}", flush=True)
            rows.append({"case": f"dask {name}, {label}", "points": points,
                         "seconds": round(seconds, 4), "points_per_s": f"{points / seconds:.4g}",
                         "peak_rss_mib": "",
                         "note": f"{blocks} blocks; identical {identical}"
                                 + ("" if label == "in process" else f"; {per_task:+.2f} ms/task")})


# --------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--dask-only", action="store_true", help="section 3 (Dask) alone")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, *rest = args.child
        if kind == "throughput":
            shape = tuple(json.loads(rest[0]))
            quantities = json.loads(rest[1])
            child_throughput(shape, quantities, int(rest[2]), rest[3])
        else:
            child_store(tuple(json.loads(rest[0])), rest[1])
        return

    import tetherjax as tj

    print(f"tetherjax {tj.__version__}, {os.cpu_count()} CPU cores, "
          f"load average {os.getloadavg()[0]:.2f} (shared machine)")
    rows = []
    cases = [
        ("all quantities", (64, 64, 64) if args.quick else (96, 96, 96), None, 3),
        ("stable only", (256, 256, 256), ["stable"], 5),
    ]
    tmp = Path(tempfile.mkdtemp(prefix="tetherjax-scaleout-"))
    try:
        dask_section(tmp, args.quick, rows)
        if args.dask_only:
            cases = []
        else:
            print("\nthroughput against forced CPU devices (each a fresh subprocess)")
        for name, shape, quantities, repeats in cases:
            points = int(np.prod(shape))
            reference = None
            for devices in (1, 2, 4):
                out = tmp / f"{name.replace(' ', '_')}-{devices}.npz"
                r = run_child(["--child", "throughput", json.dumps(shape), json.dumps(quantities),
                               str(repeats), str(out)], devices)
                data = np.load(out)
                if reference is None:
                    reference = {k: data[k] for k in data.files}
                identical = all(data[k].tobytes() == reference[k].tobytes() for k in data.files)
                rate = points / r["min_s"]
                print(f"  {name:15s} {points:>11,d} pts  {devices} device(s)  min {r['min_s']:7.3f} s"
                      f"  median {r['median_s']:7.3f} s  {rate:9.3g} pts/s  identical to 1 device: {identical}",
                      flush=True)
                rows.append({"case": f"{name}, {devices} device(s)", "points": points,
                             "seconds": round(r["min_s"], 4), "points_per_s": f"{rate:.4g}",
                             "peak_rss_mib": "", "note": f"median {r['median_s']:.4f} s; identical {identical}"})
        if args.dask_only:
            return _write_rows(rows, "scaleout-dask.csv")
        shape = (1000, 400, 250) if args.quick else (1000, 1000, 1000)
        store = tmp / "big.zarr"
        points = int(np.prod(shape))
        print(f"\n{points:,}-point exact-stability sweep into a Zarr store (1 device, child process)")
        r = run_child(["--child", "store", json.dumps(shape), str(store)])
        disk = sum(f.stat().st_size for f in store.rglob("*") if f.is_file()) / 2**20
        print(f"  {r['seconds']:.1f} s ({points / r['seconds']:.3g} pts/s incl. compilation and writes), "
              f"{r['blocks']} blocks of {r['block_shape']}, complete {r['complete']}, "
              f"{100 * r['stable_share']:.1f}% stable")
        print(f"  peak RSS {r['peak_rss_mib']:.0f} MiB (before the sweep {r['rss_before_mib']:.0f} MiB); "
              f"results {2 * points / 2**20:,.0f} MiB uncompressed, store {disk:,.0f} MiB on disk")
        rows.append({"case": f"store {points:.0e} stable", "points": points,
                     "seconds": round(r["seconds"], 2), "points_per_s": f"{points / r['seconds']:.4g}",
                     "peak_rss_mib": round(r["peak_rss_mib"], 1),
                     "note": f"{r['blocks']} blocks {r['block_shape']}; store {disk:.0f} MiB on disk"})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    _write_rows(rows, "scaleout.csv")


def _write_rows(rows: list[dict], name: str) -> None:
    results = HERE / "results"
    results.mkdir(exist_ok=True)
    note = f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}"
    with open(results / name, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["case", "points", "seconds", "points_per_s", "peak_rss_mib", "note", "machine"])
        writer.writeheader()
        for row in rows:
            writer.writerow(row | {"machine": note})
    print(f"\nwrote {results / name}")


if __name__ == "__main__":
    main()
