"""Benchmark: batched exact-boundary solves with gradients (tetherjax.find_boundary).

For each field and batch size, a batch of random systems around the Note's example is
solved for the boundary in that field, together with the gradient of every solved
value with respect to all seven parameters (one reverse pass: the points are
independent, so the gradient of the masked sum holds every point's partials).

Compile time (``.lower().compile()``) is reported apart from run time; run time is the
median (and minimum) of ``--repeats`` calls, each ended by ``block_until_ready``.  The
accuracy columns compare a random subsample with an independent reference, brentq on
the sign of the LAPACK growth rate of the state matrix (and, for λ, the whole batch
with the closed form ``lambda_crit``).

    python benchmarks/boundary.py [--sizes 10000 100000 1000000] [--fields ea_m lam]

Writes benchmarks/results/boundary.csv.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

import tetherjax as tj

# field: (bracket, sampler of the other fields) -- ranges chosen so that most draws
# have one crossing in the bracket; the fraction that does is reported.
SETUPS = {
    "ea_m": ((1.0, 1e4), {"lam": (5e-5, 3e-4), "rho_cds_m": (1e-9, 4e-9)}),
    "lam": ((0.0, 2e-3), {"ea_m": (10.0, 500.0), "rho_cds_m": (1e-9, 4e-9)}),
    "rho_cds_m": ((1e-11, 1.5e-8), {"lam": (1.3e-4, 1.7e-4), "ea_m": (150.0, 200.0)}),
    "l0": ((5e4, 1e6), {"lam": (1e-5, 2e-5), "rho_cds_m": (1e-9, 3e-9)}),
}


def make_batch(field: str, n: int, seed: int) -> tj.Params:
    rng = np.random.default_rng(seed)
    _, ranges = SETUPS[field]
    draws = {f: jnp.asarray(rng.uniform(lo, hi, n)) for f, (lo, hi) in ranges.items()}
    return tj.Params.paper(**draws).broadcast()


def solve_with_gradient(field: str, lo: float, hi: float):
    def masked_total(p):
        result = tj.find_boundary(p, field, lo, hi)
        return jnp.sum(jnp.where(result.ok, result.value, 0.0)), result

    return jax.jit(jax.value_and_grad(masked_total, has_aux=True))


def lapack_reference(p: tj.Params, field: str, lo: float, hi: float, index: int) -> float:
    point = tj.Params(**{f: float(getattr(p, f)[index]) for f in tj.FIELDS})

    def growth(y):
        a = np.asarray(tj.state_matrix(point.replace(**{field: y})))
        return float(np.max(np.linalg.eigvals(a).real))

    return scipy.optimize.brentq(growth, lo, hi, xtol=1e-300, rtol=4 * np.finfo(float).eps)


def run_one(field: str, n: int, repeats: int, check: int) -> dict:
    (lo, hi), _ = SETUPS[field]
    p = make_batch(field, n, seed=n)
    fn = solve_with_gradient(field, lo, hi)
    t0 = time.perf_counter()
    compiled = fn.lower(p).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(p))
        times.append(time.perf_counter() - t0)
    (_, result), grad = out
    value = np.asarray(result.value)
    ok = np.asarray(result.ok)
    finite_grad = all(np.isfinite(np.asarray(getattr(grad, f))[ok]).all() for f in tj.FIELDS)
    rng = np.random.default_rng(0)
    picks = rng.choice(np.flatnonzero(ok), size=min(check, int(ok.sum())), replace=False)
    errors = [
        abs(value[i] / lapack_reference(p, field, lo, hi, int(i)) - 1.0) for i in picks
    ]
    row = {
        "field": field,
        "n": n,
        "compile_s": compile_s,
        "run_median_s": statistics.median(times),
        "run_min_s": min(times),
        "repeats": repeats,
        "us_per_solve": 1e6 * statistics.median(times) / n,
        "ok_fraction": float(ok.mean()),
        "gradients_finite": bool(finite_grad),
        "checked": len(picks),
        "max_rel_err_vs_lapack": max(errors) if errors else float("nan"),
        "max_rel_err_vs_closed_form": float("nan"),
    }
    if field == "lam":
        exact = np.asarray(tj.lambda_crit(p))
        row["max_rel_err_vs_closed_form"] = float(np.max(np.abs(value[ok] / exact[ok] - 1.0)))
    return row


def side_by_side(field: str, n: int, repeats: int) -> None:
    """One run: find_boundary with gradients beside growth_rate on the same points, and
    (for λ) beside the bracketed solve that the closed form replaced."""
    from tetherjax._boundary import search

    (lo, hi), _ = SETUPS[field]
    p = make_batch(field, n, seed=n)

    def timed(fn, *args):
        compiled = jax.jit(fn).lower(*args).compile()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            times.append(time.perf_counter() - t0)
        return min(times)

    def bracketed(q):
        def total(q):
            qb, lob, hib = search._broadcast_inputs(q, lo, hi)
            fixed = jax.lax.stop_gradient(qb)
            index = search._field_index(field)
            raw = search._solve(fixed, index, lob, hib, search.DEFAULT_SAMPLES)
            value = search._implicit_root(index, raw.value, qb)
            return jnp.sum(jnp.where(raw.flag == 0, value, 0.0))

        return jax.grad(total)(q)

    t_growth = timed(tj.growth_rate, p)
    t_new = timed(lambda q: solve_with_gradient(field, lo, hi)(q)[1], p)
    print(f"\nside by side, {field}, {n} points, load average {os.getloadavg()}:")
    print(f"  growth_rate                      {t_growth:8.4f} s  {n / t_growth:10.3g} points/s")
    print(f"  find_boundary + all gradients    {t_new:8.4f} s  {n / t_new:10.3g} solves/s"
          f"  ({t_new / t_growth:.2f}x growth_rate)")  # fmt: skip
    if field == "lam":
        t_old = timed(bracketed, p)
        print(f"  bracketed solve + gradients      {t_old:8.4f} s  {n / t_old:10.3g} solves/s"
              f"  (the closed form: {t_old / t_new:.0f}x faster)")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--fields", nargs="+", default=["ea_m", "lam", "rho_cds_m"],
                        choices=sorted(SETUPS))  # fmt: skip
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--check", type=int, default=30, help="points checked vs LAPACK")
    parser.add_argument("--side-by-side", type=int, default=0, metavar="N",
                        help="only time find_boundary beside growth_rate at N points")  # fmt: skip
    args = parser.parse_args()
    if args.side_by_side:
        for field in args.fields:
            side_by_side(field, args.side_by_side, args.repeats)
        return

    machine = platform.processor() or platform.machine()
    print(f"tetherjax {tj.__version__}, jax {jax.__version__}, backend "
          f"{jax.default_backend()}, {os.cpu_count()} CPU(s), {machine}")  # fmt: skip
    try:
        print(f"load average before the run: {os.getloadavg()}")
    except OSError:
        pass
    header = (f"{'field':<10} {'n':>9} {'compile s':>10} {'median s':>9} {'min s':>8} "
              f"{'us/solve':>9} {'ok':>6} {'err vs LAPACK':>14} {'err vs closed':>14}")  # fmt: skip
    print(header)
    rows = []
    for field in args.fields:
        for n in args.sizes:
            row = run_one(field, n, args.repeats, args.check)
            rows.append(row)
            print(
                f"{field:<10} {n:>9} {row['compile_s']:>10.2f} {row['run_median_s']:>9.3f} "
                f"{row['run_min_s']:>8.3f} {row['us_per_solve']:>9.3f} "
                f"{row['ok_fraction']:>6.3f} {row['max_rel_err_vs_lapack']:>14.2e} "
                f"{row['max_rel_err_vs_closed_form']:>14.2e}",
                flush=True,
            )
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average at the end of the run: {load}")
    for row in rows:
        row["load_average"] = load
    out = Path(__file__).parent / "results" / "boundary.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
