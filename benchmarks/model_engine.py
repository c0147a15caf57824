"""The generic engine's speed on the Note beside the fast path, in the same run, and
their agreement on many random points (issue 17); and its compile time against the
number of states (issue 22).

    python benchmarks/model_engine.py [N]             (default N = 100000)
    python benchmarks/model_engine.py --compile       compile time against n

Generic = tetherjax.models.note_newton: the Note's equations alone (Newton steady
state from a perturbed guess, autodiff Jacobian, Samuelson-Berkowitz characteristic
polynomial for n <= 8 and La Budde beyond, Aberth roots, Liénard-Chipart); declared =
tetherjax.models.note (closed-form steady state); fast = tj.Params & co.  Each kernel
is compiled first, then timed (best of 3, block_until_ready).  Timings on a shared
machine are noisy; the ratios matter.

--compile: for the Note's equations (n = 4), the reel (5) and the bead tether at
n = 2, 3 segments (8, 12 states), each kernel's first call on 1000 points in a fresh
process with the compilation cache off (first call minus a second call: the compile
and trace time), each under a time limit (--limit, default 300 s).  Written to
benchmarks/results/model_compile.csv with the load average.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import tetherjax as tj  # noqa: E402
from domain import random_params  # noqa: E402
from tetherjax.models import note, note_newton  # noqa: E402


def best(fn, *args, repeat=3):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return min(times)


def main(n: int) -> None:
    p = random_params(np.random.default_rng(0), n)
    q = {m.name: m.params(**{f: jnp.asarray(getattr(p, f)) for f in tj.FIELDS}) for m in (note, note_newton)}
    print(f"{n} random points of the whole domain (tests/domain.py), {jax.devices()[0].platform}")
    print(f"{'kernel':<14} {'fast (s)':>10} {'declared (s)':>13} {'generic (s)':>12} {'generic/fast':>13}")
    rows = [
        ("steady state", tj.equilibrium, lambda m: m.equilibrium),
        ("eigenvalues", tj.eigenvalues, lambda m: m.eigenvalues),
        ("is_stable", tj.is_stable, lambda m: m.is_stable),
    ]
    for label, fast, generic in rows:
        tf = best(fast, p)
        td = best(generic(note), q["note"])
        tg = best(generic(note_newton), q["note-newton"])
        print(f"{label:<14} {tf:>10.4f} {td:>13.4f} {tg:>12.4f} {tg / tf:>12.0f}x")

    eq = note_newton.equilibrium(q["note-newton"])
    ref = tj.equilibrium(p)
    ok = np.asarray(eq.valid)
    exact = np.stack([np.asarray(ref.X), np.asarray(ref.Z)], -1)
    state = np.asarray(eq.state)[:, :2]
    rel = np.abs(state - exact)[ok].max(-1) / np.abs(exact[ok]).max(-1)
    print(f"\nsteady state: Newton valid at {ok.sum()} of {np.asarray(ref.valid).sum()} points with one; "
          f"wrong-branch or finite-where-none: {int(np.sum(ok & ~np.asarray(ref.valid)))}; "
          f"max normwise rel. error {rel.max():.2e}")
    got = np.asarray(note_newton.eigenvalues(q["note-newton"]))
    fast_ev = np.asarray(tj.eigenvalues(p))
    fin = np.isfinite(got).all(-1)
    dist = (np.abs(got[fin][:, :, None] - fast_ev[fin][:, None, :]).min(-1).max(-1)
            / np.abs(fast_ev[fin]).max(-1))  # fmt: skip
    print(f"eigenvalues: max distance / spectral radius {dist.max():.2e}, "
          f"99.99% quantile {np.quantile(dist, 0.9999):.2e}")

    m = min(n, 2000)
    sub = jax.tree.map(lambda v: v[:m], p)
    lam_star = np.asarray(tj.lambda_crit(sub))
    lo, hi = jnp.asarray(lam_star / 4), jnp.asarray(lam_star * 4)
    qs = note_newton.params(**{f: jnp.asarray(getattr(sub, f)) for f in tj.FIELDS})
    solve = lambda r: note_newton.find_boundary(r, "lam", lo, hi).value  # noqa: E731
    tb = best(solve, qs, repeat=1)
    tf = best(tj.lambda_crit, sub)
    value = np.asarray(solve(qs))
    okb = np.isfinite(value)
    print(f"lambda*: generic boundary solve {tb:.3f} s vs closed form {tf:.4f} s on {m} points "
          f"({tb / tf:.0f}x); solved at {okb.sum()} of {np.isfinite(lam_star).sum()}; "
          f"max rel. difference {np.max(np.abs(value[okb] - lam_star[okb]) / lam_star[okb]):.2e}")


KERNELS = ("equilibrium", "is_stable", "growth_rate", "eigenvalues", "find_boundary", "criticality")
MODELS = {"note": "tj.models.note", "reel": "tj.models.reel", "beads(2)": "tj.models.beads(2)",
          "beads(3)": "tj.models.beads(3)"}


def compile_child(model_expr: str, kernel: str) -> None:
    """One kernel's first and second call on 1000 points (run in a fresh process)."""
    m = eval(model_expr, {"tj": tj})  # noqa: S307 - one of MODELS, never user input
    lam = jnp.geomspace(2e-6, 1e-4, 1000)
    p = m.params(lam=lam)
    calls = {
        "equilibrium": lambda: m.equilibrium(p),
        "is_stable": lambda: m.is_stable(p),
        "growth_rate": lambda: m.growth_rate(p),
        "eigenvalues": lambda: m.eigenvalues(p),
        "find_boundary": lambda: m.find_boundary(m.params(), "lam", 1e-7, 1e-3),
        "criticality": lambda: m.criticality(m.params(), "lam", 1e-7, 1e-3),
    }
    t = time.perf_counter()
    jax.block_until_ready(calls[kernel]())
    first = time.perf_counter() - t
    t = time.perf_counter()
    jax.block_until_ready(calls[kernel]())
    print(f"{len(m.state_names)} {first - (time.perf_counter() - t):.3f}")


def compile_table(limit: float) -> None:
    import csv
    import os
    import subprocess

    rows = []
    print(f"{'model':<10} {'n':>3} " + " ".join(f"{k:>13}" for k in KERNELS))
    for name, expr in MODELS.items():
        cells, n = {}, "?"
        for kernel in KERNELS:
            cmd = [sys.executable, __file__, "--compile-child", expr, kernel]
            env = dict(os.environ, TETHERJAX_CACHE_DIR="off", JAX_COMPILATION_CACHE_DIR="")
            try:
                out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=limit)
                if out.returncode != 0:
                    cells[kernel] = "error"
                    print(out.stderr[-600:], file=sys.stderr)
                else:
                    n, sec = out.stdout.split()[-2:]
                    cells[kernel] = f"{float(sec):.1f}"
            except subprocess.TimeoutExpired:
                cells[kernel] = f">{limit:.0f}"
        rows.append({"model": name, "n": n, **cells})
        print(f"{name:<10} {n:>3} " + " ".join(f"{cells[k]:>13}" for k in KERNELS), flush=True)
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"compile + trace seconds of the first call, cache off; load average {load}")
    out = Path(__file__).resolve().parent / "results" / "model_compile.csv"
    with open(out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["model", "n", *KERNELS, "load_average"])
        writer.writeheader()
        writer.writerows([{**r, "load_average": load} for r in rows])
    print(f"wrote {out}")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--compile-child"]:
        compile_child(sys.argv[2], sys.argv[3])
    elif sys.argv[1:2] == ["--compile"]:
        limit = float(sys.argv[sys.argv.index("--limit") + 1]) if "--limit" in sys.argv else 300.0
        compile_table(limit)
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
