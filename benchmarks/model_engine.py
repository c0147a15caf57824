"""The generic engine's speed on the Note beside the fast path, in the same run, and
their agreement on many random points (issue 17); and its compile time against the
number of states (issue 22).

    python benchmarks/model_engine.py [N]             (default N = 100000)
    python benchmarks/model_engine.py --compile       compile time against n
    python benchmarks/model_engine.py --throughput [N] points/s against n (default 10^6)

Generic = tetherjax.models.note_newton: the Note's equations alone (Newton steady
state from a perturbed guess, autodiff Jacobian, Samuelson-Berkowitz characteristic
polynomial for n <= 8 and La Budde beyond, Aberth roots, Liénard-Chipart); declared =
tetherjax.models.note (closed-form steady state); fast = tj.Params & co.  Each kernel
is compiled first, then timed (best of 3, block_until_ready).  Timings on a shared
machine are noisy; the ratios matter.

--throughput: points per second of is_stable, growth_rate and eigenvalues for the
Note (declared structure on N points and Newton alone on N/10, against the fast path
on the same points), the reel (5 states, N points) and the bead tether at 2, 3, 4, 8,
16 segments (8-64 states; N/(4k²) points, at least 200), each against numpy.linalg.eigvals on the same stacked Jacobians (ours
includes the steady state and the Jacobian; numpy's does not), with the method used.
Written to benchmarks/results/model_throughput.csv with the load average.

--compile: for the Note's equations (n = 4, declared and Newton), the reel (5) and the
bead tether at 2, 3, 4, 16 segments (8-64 states), each kernel's first call on 1000 points in a fresh
process with the compilation cache off (first call minus a second call: the compile
and trace time), each under a time limit (--limit, default 300 s).  Written to
benchmarks/results/model_compile.csv with the load average.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import tetherjax as tj  # noqa: E402
from domain import random_params  # noqa: E402
from tetherjax.models import beads, note, note_newton, reel  # noqa: E402


def best(fn, *args, repeat=3):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return min(times)


def random_model_params(m: tj.Model, n: int, seed: int = 0):
    """n points of ``m`` with λ and EA/m spread over two decades around the defaults
    (the other parameters at theirs)."""
    rng = np.random.default_rng(seed)
    return m.params(lam=jnp.asarray(m.defaults["lam"] * 10 ** rng.uniform(-1, 1, n)),
                    ea_m=jnp.asarray(m.defaults["ea_m"] * 10 ** rng.uniform(-1, 1, n)))  # fmt: skip


def numpy_eigvals_rate(m: tj.Model, q) -> float:
    """Points per second of numpy.linalg.eigvals on the stacked Jacobians (the
    Jacobians computed beforehand, not counted)."""
    jac = np.asarray(m.jacobian(q))
    jac = jac[np.isfinite(jac).all((-1, -2))]
    t = time.perf_counter()
    np.linalg.eigvals(jac)
    return len(jac) / (time.perf_counter() - t)


def method(m: tj.Model, kernel: str) -> str:
    from tetherjax._spectrum.polynomial import BERKOWITZ_N, POLYNOMIAL_N

    if kernel in m.kernels:
        return "declared (fast path)"
    from tetherjax._spectrum.roots import lapack_eigenvalues

    steady = "declared steady state, " if m.closed_form is not None and m is not note else ""
    if m.n_states > POLYNOMIAL_N:
        return steady + "LAPACK geev"
    if kernel in ("eigenvalues", "growth_rate") and lapack_eigenvalues(m):
        return steady + "LAPACK geev"
    poly = "Berkowitz" if m.n_states <= BERKOWITZ_N else "Berkowitz rolled"
    return steady + f"{poly} + " + ("Routh" if kernel == "is_stable" else "Aberth")


def throughput(n: int) -> None:
    """The table of issue 22.2: points per second of the generic kernels against the
    fast path (the Note) and against numpy.linalg.eigvals (every model), in one run."""
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"throughput, {jax.devices()[0].platform}, load average {load} at the start")
    print(f"{'model':<12} {'n':>3} {'points':>8} {'kernel':<12} {'points/s':>10} {'vs fast':>8} "
          f"{'vs numpy':>9}  method")
    p = random_params(np.random.default_rng(0), n)
    fields = {f: jnp.asarray(getattr(p, f)) for f in tj.FIELDS}
    fast = {"is_stable": tj.is_stable, "growth_rate": tj.growth_rate, "eigenvalues": tj.eigenvalues,
            "equilibrium": tj.equilibrium}  # fmt: skip
    rows = []

    def emit(*r):
        rows.append(r)
        vs_fast = f"{r[5]:>7.2f}x" if np.isfinite(r[5]) else f"{'':>8}"
        print(f"{r[0]:<12} {r[1]:>3} {r[2]:>8} {r[3]:<12} {r[4]:>10.3g} {vs_fast} {r[6]:>8.2f}x  {r[7]}",
              flush=True)

    for m, count in ((note, n), (note_newton, max(200, n // 10))):
        sub = jax.tree.map(lambda v: v[:count], p)
        q = m.params(**{f: v[:count] for f, v in fields.items()})
        rate_np = numpy_eigvals_rate(m, q)
        for kernel in ("equilibrium", "is_stable", "growth_rate", "eigenvalues"):
            t = best(getattr(m, kernel), q)
            tf = best(fast[kernel], sub)
            emit(m.name, m.n_states, count, kernel, count / t, tf / t, (count / t) / rate_np,
                 method(m, kernel) if kernel != "equilibrium" else
                 ("declared closed form" if m.closed_form else "trust-region Newton"))  # fmt: skip
    sizes = [(reel, n)] + [(beads(k), max(200, n // (4 * k * k))) for k in (2, 3, 4, 8, 16)]
    for m, count in sizes:
        q = random_model_params(m, count)
        rate_np = numpy_eigvals_rate(m, q)
        for kernel in ("is_stable", "growth_rate", "eigenvalues"):
            t = best(getattr(m, kernel), q)
            emit(m.name, m.n_states, count, kernel, count / t, float("nan"), (count / t) / rate_np,
                 method(m, kernel))
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average {load} at the end; 'vs fast' = the fast path's time / ours (1 = as fast), "
          f"'vs numpy' = our points/s / numpy.linalg.eigvals' on the same Jacobians")
    out = Path(__file__).resolve().parent / "results" / "model_throughput.csv"
    with open(out, "w") as f:
        f.write("model,n,points,kernel,points_per_s,fast_time_over_ours,ours_over_numpy,method,load_average\n")
        for r in rows:
            f.write(",".join(str(x) for x in r) + f",{load}\n")
    print(f"wrote {out}")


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
MODELS = {"note": "tj.models.note", "note_newton": "tj.models.note_newton", "reel": "tj.models.reel",
          **{f"beads({k})": f"tj.models.beads({k})" for k in (2, 3, 4, 16)}}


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
    elif sys.argv[1:2] == ["--throughput"]:
        throughput(int(sys.argv[2]) if len(sys.argv) > 2 else 1_000_000)
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
