"""Spectrum kernel, growth rate and Routh-Hurwitz classification against LAPACK.

    python benchmarks/spectrum.py                      # sizes 1e3 .. 1e7
    python benchmarks/spectrum.py --sizes 1e3 1e6 1e8  # any sizes
    python benchmarks/spectrum.py --sizes 1e5 1e6 --one-core   # and pinned to one core

Each size runs in a fresh child process, so that its JIT compile time and its peak
memory (resident-set high-water mark) are its own.  Side by side in every child, on the
same random parameter points (the Note's three groups, other fields the Note's):

  tetherjax.eigenvalues   all four eigenvalues, elementwise quartic kernel
  ... out=                the same, written into the previous result's memory (donated)
  tetherjax.growth_rate   largest real part
  tetherjax.is_stable     Routh-Hurwitz, elementwise over random points
  ...least_stable_mode    growth rate and frequency of the least stable mode
  numpy.linalg.eigvals    stacked (N, 4, 4) state matrices, LAPACK   (N <= --baseline-max)
  jnp.linalg.eigvals      under jit, LAPACK through XLA              (N <= --baseline-max)
  python loop             numpy.linalg.eig one matrix at a time      (--loop-n points)
  jax.jit(tetherjax.X)    the kernels inside a user's own jit (the in-graph guard)
  tetherjax.sweep         the sweep engine's growth rate and frequency on a grid of N
                          (against least_stable_mode: host copy and Dataset included)

The column t/top is a row's time per point over the top-level kernel's (a user's jit,
the sweep); the load average at the end of the run is printed beside the table.

plus is_stable on a cube grid built inside the kernel from three 1-D axes.  Sizes above
the chunk size are evaluated chunk by chunk (memory stays bounded).  Speed-ups are
ratios of points/s in the same child; above --baseline-max they are taken against the
baseline at --baseline-max in the same run (marked '*').  Results: a table on stdout,
benchmarks/results/spectrum.csv and spectrum.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CHUNK = 1 << 22


def _timed(fn, *args, repeats=5):
    """(first-call seconds including compilation, median steady seconds).  Compile
    time is reported as first call minus a steady call, clamped at zero (timer noise
    can exceed the compile time of a tiny program)."""
    import jax

    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - start)
    runs.sort()
    return first, runs[len(runs) // 2]


def _points(n, seed=0):
    import numpy as np

    import tetherjax as tj

    rng = np.random.default_rng(seed)
    return tj.Params.paper(
        lam=10 ** rng.uniform(-7.0, -3.0, n),
        ea_m=10 ** rng.uniform(np.log10(0.5), 3.0, n),
        rho_cds_m=10 ** rng.uniform(-11.0, -8.0, n),
    ).broadcast()


def child(n: int, baseline_max: int, loop_n: int, grid: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    import tetherjax as tj

    rows = {}
    chunk = min(n, CHUNK)
    calls = -(-n // chunk)
    p = jax.device_put(_points(chunk))
    for name, fn in (
        ("tetherjax.eigenvalues", tj.eigenvalues),
        ("tetherjax.growth_rate", tj.growth_rate),
        ("tetherjax.is_stable", tj.is_stable),
        ("tetherjax.least_stable_mode", tj.least_stable_mode),
    ):
        first, run = _timed(fn, p)
        rows[name] = {"compile_s": max(first - run, 0.0), "run_s": run * calls}
    # Inside a user's own jax.jit: the kernels are traced into the caller's program,
    # with the in-graph guard (the two-stage call is the top level's).
    for name, fn in (("eigenvalues", tj.eigenvalues), ("growth_rate", tj.growth_rate), ("is_stable", tj.is_stable)):
        first, run = _timed(jax.jit(lambda q, fn=fn: fn(q)), p)
        rows[f"jax.jit(tetherjax.{name})"] = {"compile_s": max(first - run, 0.0), "run_s": run * calls,
                                              "top_level": f"tetherjax.{name}"}
    # The sweep engine's spectrum quantities on a grid of as many points (λ × EA/m,
    # the Note's drag): growth rate and frequency, no store, no progress bar.
    side = int(round(chunk ** 0.5))
    axes = {"lam": np.geomspace(1e-7, 1e-3, side), "ea_m": np.geomspace(0.5, 1e3, side)}
    start = time.perf_counter()
    tj.sweep(axes, quantities=["growth_rate", "frequency"], quiet=True)
    first = time.perf_counter() - start
    runs = []
    for _ in range(3):
        start = time.perf_counter()
        tj.sweep(axes, quantities=["growth_rate", "frequency"], quiet=True)
        runs.append(time.perf_counter() - start)
    run = sorted(runs)[1]
    rows[f"tetherjax.sweep growth+frequency {side}^2"] = {
        "compile_s": max(first - run, 0.0), "run_s": run, "points": side * side,
        "top_level": "tetherjax.least_stable_mode"}
    # The same eigenvalues written into the previous result's memory (out=, donated):
    # no fresh 64-MB output for the operating system to map and zero at each call.
    held = [tj.eigenvalues(p)]

    def reusing(q):
        held.append(tj.eigenvalues(q, out=held.pop()))
        return held[-1]

    first, run = _timed(reusing, p)
    rows["tetherjax.eigenvalues out="] = {"compile_s": max(first - run, 0.0), "run_s": run * calls}
    # Accuracy against LAPACK on (a sample of) the same points.
    sample = min(chunk, 200_000)
    ps = jax.tree.map(lambda x: x[:sample], p)
    a_np = np.asarray(tj.state_matrix(ps))
    ref = np.linalg.eigvals(a_np)
    ours = np.asarray(tj.eigenvalues(ps))
    dist = np.abs(ours[:, :, None] - ref[:, None, :]).min(axis=2).max(axis=1)
    rel = float((dist / np.abs(ref).max(axis=1)).max())
    growth_err = float(
        (np.abs(np.asarray(tj.growth_rate(ps)) - ref.real.max(axis=1)) / np.abs(ref).max(axis=1)).max()
    )
    rows["tetherjax.eigenvalues"]["max_rel_err"] = rel
    rows["tetherjax.growth_rate"]["max_rel_err"] = growth_err
    rh = np.asarray(tj.is_stable(ps))
    clear = np.abs(ref.real.max(axis=1)) > 1e-11 * np.abs(ref).max(axis=1)
    rows["tetherjax.is_stable"]["disagreements"] = int(np.sum(rh[clear] != (ref.real.max(axis=1)[clear] < 0)))
    if n <= baseline_max:
        a = np.asarray(tj.state_matrix(p))
        start = time.perf_counter()
        np.linalg.eigvals(a)
        rows["numpy.linalg.eigvals"] = {"compile_s": 0.0, "run_s": time.perf_counter() - start}
        a_dev = jnp.asarray(a)
        first, run = _timed(jax.jit(jnp.linalg.eigvals), a_dev, repeats=2)
        rows["jnp.linalg.eigvals"] = {"compile_s": max(first - run, 0.0), "run_s": run}
    if n == loop_n:
        a = np.asarray(tj.state_matrix(jax.tree.map(lambda x: x[:loop_n], p)))
        start = time.perf_counter()
        for m in a:
            np.linalg.eig(m)
        rows["python loop"] = {"compile_s": 0.0, "run_s": time.perf_counter() - start}
    if grid:
        def cube(lam, ea, rho):
            q = tj.Params.paper(lam=lam[:, None, None], ea_m=ea[None, :, None], rho_cds_m=rho[None, None, :])
            return tj.is_stable(q)

        axes = (jnp.geomspace(1e-7, 1e-3, grid), jnp.geomspace(0.5, 1e3, grid), jnp.geomspace(1e-11, 1e-8, grid))
        first, run = _timed(jax.jit(cube), *axes)
        rows[f"is_stable {grid}^3 grid in-kernel"] = {"compile_s": first - run, "run_s": run, "points": grid**3}
    for r in rows.values():
        r.setdefault("points", n if "loop" not in str(r) else n)
    if "python loop" in rows:
        rows["python loop"]["points"] = loop_n
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"n": n, "rows": rows, "peak_rss_mb": rss, "interleaving": tj.loop_interleaving()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", type=float, default=[1e3, 1e4, 1e5, 1e6, 1e7])
    parser.add_argument("--baseline-max", type=float, default=1e6)
    parser.add_argument("--loop-n", type=int, default=1000)
    parser.add_argument("--grid", type=int, default=256, help="cube grid side (0 to skip)")
    parser.add_argument("--one-core", action="store_true",
                        help="also run every size pinned to one core (taskset -c 0), side by side")
    parser.add_argument("--out", default=str(HERE / "results"))
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        grid = args.grid if args.child == max(int(s) for s in args.sizes) else 0
        print(json.dumps(child(args.child, int(args.baseline_max), args.loop_n, grid)))
        return

    import platform

    import shutil

    results = []
    pins = [""] + (["taskset -c 0"] if args.one_core and shutil.which("taskset") else [])
    for n in sorted(int(s) for s in args.sizes):
        for pin in pins:
            cmd = pin.split() + [sys.executable, __file__, "--child", str(n), "--baseline-max", str(args.baseline_max),
                                 "--loop-n", str(args.loop_n), "--grid", str(args.grid) if not pin else "0",
                                 "--sizes", *map(str, args.sizes)]
            env = dict(os.environ, TETHERJAX_CACHE_DIR="off")
            out = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if out.returncode != 0:
                sys.exit(f"child for N={n} failed:\n{out.stderr}")
            res = json.loads(out.stdout.strip().splitlines()[-1])
            if pin:  # one-core rows, compared with the one-core baseline of the same child
                res["rows"] = {f"{k} [1 core]": v for k, v in res["rows"].items()}
            results.append(res)
            print(f"  measured N = {n:.0e} {pin}", file=sys.stderr)

    base_np = base_jnp = base_loop = None
    table = []
    for res in results:
        rows = res["rows"]
        rate = {k: v["points"] / v["run_s"] for k, v in rows.items()}
        one = any(k.endswith("[1 core]") for k in rows)
        tag = " [1 core]" if one else ""
        base_np = rate.get("numpy.linalg.eigvals" + tag, base_np if not one else None)
        base_jnp = rate.get("jnp.linalg.eigvals" + tag, base_jnp if not one else None)
        base_loop = rate.get("python loop" + tag, base_loop)
        star = "" if "numpy.linalg.eigvals" + tag in rows else "*"
        for k, v in rows.items():
            table.append({
                "N": v["points"], "method": k, "compile_s": v["compile_s"], "run_s": v["run_s"],
                "points_per_s": rate[k],
                "x_numpy": (rate[k] / base_np if base_np else float("nan")),
                "x_jnp": (rate[k] / base_jnp if base_jnp else float("nan")),
                "x_loop": (rate[k] / base_loop if base_loop else float("nan")),
                "time_vs_top_level": (rate[v["top_level"] + tag] / rate[k] if v.get("top_level") else float("nan")),
                "baseline": star,
                "max_rel_err": v.get("max_rel_err", float("nan")),
                "disagreements": v.get("disagreements", ""),
                "peak_rss_mb": res["peak_rss_mb"],
            })
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}"
    import jax

    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"\nMachine: {machine}; jax {jax.__version__}, float64; loop interleaving: {results[0]['interleaving']}")
    print(f"Load average (1/5/15 min) at the end of the run: {load}")
    head = (f"{'N':>10} {'method':<40} {'compile s':>9} {'run s':>9} {'points/s':>10} {'x numpy':>8} {'x jnp':>8} "
            f"{'x loop':>8} {'t/top':>6} {'rel err':>8} {'peak MB':>8}")
    print(head)
    for r in table:
        print(f"{r['N']:>10.0e} {r['method']:<40} {r['compile_s']:>9.3f} {r['run_s']:>9.4f} {r['points_per_s']:>10.3g} "
              f"{r['x_numpy']:>7.1f}{r['baseline'] or ' '} {r['x_jnp']:>7.1f}{r['baseline'] or ' '} {r['x_loop']:>8.0f} "
              f"{r['time_vs_top_level']:>6.2f} {r['max_rel_err']:>8.1e} {r['peak_rss_mb']:>8.0f}")
    print("t/top: a row's time per point over the top-level call's (a user's jax.jit, the sweep engine)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for r in table:
        r["load_average"] = load
    with open(out / "spectrum.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for method in dict.fromkeys(r["method"] for r in table):
        pts = [(r["N"], r["points_per_s"]) for r in table if r["method"] == method]
        ax.plot(*zip(*pts), "o-" if len(pts) > 1 else "s", label=method)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("points N")
    ax.set_ylabel("throughput (points/s)")
    ax.set_title(f"Spectrum and stability throughput, float64\n{machine}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "spectrum.png", dpi=120)
    print(f"\nwrote {out / 'spectrum.csv'} and {out / 'spectrum.png'}")


if __name__ == "__main__":
    main()
