"""Sweep benchmark: throughput of the exact-stability sweep and peak memory.

    python benchmarks/sweep.py            # full run (about a minute on 2 cores)
    python benchmarks/sweep.py --quick    # smaller grids
    python benchmarks/sweep.py --big      # also every quantity over 10⁸ points (minutes)

1. Throughput: ``tetherjax.sweep(..., quantities=["stable"])`` over a 256³
   λ × EA/m × ρ_s C_D S/m grid, end to end (from the 1-D axes to the xarray Dataset),
   compiled and warmed first (WARM_RUNS runs), then timed, each result kept until the
   next is made; min and median of the repeats.  Beside it, the
   baseline: the elementwise ``is_stable`` on the same points (jitted, one
   EA/m × ρ slab of the grid at a time), and the number of points where the two differ
   (the accuracy column; differences can only be round-off ties at λ = λ*).
2. Peak memory: each grid size runs in a fresh subprocess, which sweeps once (to
   compile), resets the kernel's peak-RSS counter, sweeps again and reports the peak.
   "working" = peak RSS - RSS before the sweep - the output arrays: the memory the
   sweep needs beyond its result, which chunking keeps independent of the grid size.

Results are printed as a table and written to benchmarks/results/sweep.csv.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _common import axes, vm_mib

HERE = Path(__file__).resolve().parent

# name: (grid side sizes (λ, EA/m, ρ), quantities)
MEMORY_CASES = {
    "stable 64³": ((64, 64, 64), ["stable"]),
    "stable 128³": ((128, 128, 128), ["stable"]),
    "stable 256³": ((256, 256, 256), ["stable"]),
    "stable 10⁸ (1000×400×250)": ((1000, 400, 250), ["stable"]),
    "stable+λ* 512³": ((512, 512, 512), ["stable", "lambda_crit", "lambda_crit_approx"]),
    "all 24³": ((24, 24, 24), None),
    "all 48³": ((48, 48, 48), None),
    "all 96³": ((96, 96, 96), None),
    "all 160³": ((160, 160, 160), None),
}
BIG_CASES = {
    "all 10⁸ (1000×400×250)": ((1000, 400, 250), None),
}
MEMORY_CASES.update(BIG_CASES)
QUICK_CASES = ["stable 64³", "stable 128³", "stable 256³", "all 24³", "all 48³"]




# --------------------------------------------------------------------------- memory




def child(case: str) -> None:
    """Run one memory case and print a JSON line."""
    import gc

    import tetherjax as tj

    shape, quantities = MEMORY_CASES[case]
    ax = axes(*shape)
    start = time.perf_counter()
    ds = tj.sweep(ax, quantities=quantities, quiet=True)  # compile + first run
    first = time.perf_counter() - start
    del ds
    gc.collect()
    try:
        Path("/proc/self/clear_refs").write_text("5")  # reset VmHWM to the current RSS
        reset = True
    except OSError:
        reset = False
    before = vm_mib("VmRSS")
    start = time.perf_counter()
    ds = tj.sweep(ax, quantities=quantities, quiet=True)
    seconds = time.perf_counter() - start
    peak = vm_mib("VmHWM")
    output = sum(v.nbytes for v in ds.variables.values()) / 2**20
    points = int(np.prod(shape))
    print(
        json.dumps(
            {
                "case": case,
                "points": points,
                "quantities": "all" if quantities is None else "+".join(quantities),
                "seconds": seconds,
                "first_seconds": first,
                "points_per_s": points / seconds,
                "rss_before_mib": before,
                "peak_rss_mib": peak,
                "output_mib": output,
                "working_mib": peak - before - output,
                "peak_reset": reset,
            }
        )
    )


def memory_table(cases: list[str]) -> list[dict]:
    rows = []
    for case in cases:
        out = subprocess.run(
            [sys.executable, __file__, "--child", case], capture_output=True, text=True, check=True
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(
            f"  {case:28s} {r['points']:>12,d} pts  {r['seconds']:8.3f} s  {r['points_per_s']:9.3g} pts/s"
            f"  peak {r['peak_rss_mib']:8.1f} MiB  output {r['output_mib']:8.1f} MiB"
            f"  working {r['working_mib']:7.1f} MiB",
            flush=True,
        )
    return rows


# --------------------------------------------------------------------------- throughput


WARM_RUNS = 4
"""Runs of the throughput sweep before timing (the first compiles)."""


def throughput(n: int, repeats: int) -> dict:
    import jax

    import tetherjax as tj

    ax = axes(n, n, n)
    points = n**3
    # Compile, then warm: the first few runs after compiling are slower while the
    # allocator's pools grow (measured: 21, 18, 13, 14 ms, then 8-11 ms).
    for _ in range(WARM_RUNS):
        tj.sweep(ax, quantities=["stable"], quiet=True)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        ds = tj.sweep(ax, quantities=["stable"], quiet=True)
        times.append(time.perf_counter() - start)
        stable = ds.stable.values
        del ds

    # Baseline: elementwise is_stable, one (λ, ρ) slab per EA/m value (jitted once).
    @jax.jit
    def slab(ea):
        p = tj.Params.paper(lam=ax["lam"][:, None], ea_m=ea, rho_cds_m=ax["rho_cds_m"][None, :])
        return tj.is_stable(p)

    jax.block_until_ready(slab(ax["ea_m"][0]))
    base_times, mismatches = [], 0
    for r in range(max(1, repeats // 3)):
        start = time.perf_counter()
        out = np.empty((n, n, n), dtype=bool)
        for i, ea in enumerate(ax["ea_m"]):
            out[:, i, :] = np.asarray(slab(ea))
        base_times.append(time.perf_counter() - start)
        if r == 0:
            mismatches = int((out != stable).sum())
    return {
        "points": points,
        "sweep_min_s": min(times),
        "sweep_median_s": statistics.median(times),
        "baseline_min_s": min(base_times),
        "mismatches": mismatches,
        "stable_share": float(stable.mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller memory cases, fewer repeats")
    parser.add_argument("--big", action="store_true", help="also every quantity over 10⁸ points (minutes)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child)
        return

    import tetherjax as tj

    cpus = os.cpu_count()
    load = os.getloadavg()[0]
    print(f"tetherjax {tj.__version__}, {cpus} CPU cores, load average {load:.2f} (shared machine)")
    repeats = 5 if args.quick else 15
    t = throughput(256, repeats)
    print(
        f"\n256³ exact-stability sweep ({t['points']:,} points, {100 * t['stable_share']:.1f}% stable), "
        f"end to end into the Dataset:\n"
        f"  sweep (lambda_form + stable_in_lambda over λ):  min {t['sweep_min_s'] * 1e3:7.1f} ms"
        f"  median {t['sweep_median_s'] * 1e3:7.1f} ms  ->  {t['points'] / t['sweep_min_s']:.3g} points/s"
        f" (median {t['points'] / t['sweep_median_s']:.3g})\n"
        f"  baseline (elementwise is_stable, per slab):     min {t['baseline_min_s'] * 1e3:7.1f} ms"
        f"  ->  {t['points'] / t['baseline_min_s']:.3g} points/s"
        f"  (speed-up {t['baseline_min_s'] / t['sweep_min_s']:.1f}x)\n"
        f"  points where the two differ: {t['mismatches']}"
    )
    print("\nPeak memory (each case in a fresh process, second run after compilation):")
    cases = QUICK_CASES if args.quick else [c for c in MEMORY_CASES if c not in BIG_CASES]
    if args.big:
        cases += list(BIG_CASES)
    rows = memory_table(cases)

    results = HERE / "results"
    results.mkdir(exist_ok=True)
    path = results / "sweep.csv"
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["case", "points", "quantities", "seconds", "points_per_s", "peak_rss_mib", "output_mib", "working_mib", "note"])
        note = f"{cpus} cores, load {load:.2f}"
        writer.writerow(["throughput 256³ stable (min)", t["points"], "stable", f"{t['sweep_min_s']:.5f}", f"{t['points'] / t['sweep_min_s']:.4g}", "", "", "", note])
        writer.writerow(["throughput 256³ stable (median)", t["points"], "stable", f"{t['sweep_median_s']:.5f}", f"{t['points'] / t['sweep_median_s']:.4g}", "", "", "", note])
        writer.writerow(["baseline 256³ elementwise is_stable (min)", t["points"], "stable", f"{t['baseline_min_s']:.5f}", f"{t['points'] / t['baseline_min_s']:.4g}", "", "", "", f"mismatches {t['mismatches']}"])
        for r in rows:
            writer.writerow([r["case"], r["points"], r["quantities"], f"{r['seconds']:.4f}", f"{r['points_per_s']:.4g}", f"{r['peak_rss_mib']:.1f}", f"{r['output_mib']:.1f}", f"{r['working_mib']:.1f}", note])
    print(f"\nwrote {path.relative_to(HERE.parent)}")


if __name__ == "__main__":
    main()
