"""Benchmark: the first Lyapunov coefficient along a boundary curve of 1e4 points.

The curve is λ*(EA/m) at the Note's drag, EA/m geometric in [0.6, 200] N/kg.  Three
timings, each compiled first and then the median / minimum of ``--repeats`` calls
ended by ``block_until_ready``:

* ``find_boundary`` alone (the baseline: the boundary solve of 33 samples + Chandrupatla),
* ``tj.criticality`` (that solve + l1, ω0, transversality and the limit cycle),
* ``criticality_at`` on the closed-form λ* (``lambda_crit``; no search).

Accuracy: l1 on a random subsample recomputed with the analytic state matrix of
Eqs. (15)-(16) in place of the autodiff Jacobian (eigenvectors and resolvents from it),
and the fraction of points with a Hopf flag OK.  Timings on a shared machine are noisy.

    python benchmarks/criticality.py [--n 10000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

import tetherjax as tj
from tetherjax._criticality.map import on_lambda_boundary


def timed(fn, repeats):
    out = fn()
    jax.block_until_ready(out)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return out, statistics.median(ts), min(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    ea = jnp.geomspace(0.6, 200.0, args.n)
    p = tj.Params.paper(ea_m=ea)
    print(f"{args.n} points on λ*(EA/m), ρ_s C_D S/m = 2e-9 1/m; backend {jax.default_backend()}")
    t0 = time.perf_counter()
    jax.block_until_ready(tj.criticality(p, "lam", 1e-8, 1e-3).l1)
    print(f"  first call of tj.criticality (compile + run): {time.perf_counter() - t0:.1f} s")
    b, med_b, min_b = timed(lambda: tj.find_boundary(p, "lam", 1e-8, 1e-3).value, args.repeats)
    c, med_c, min_c = timed(lambda: tj.criticality(p, "lam", 1e-8, 1e-3), args.repeats)
    d, med_d, min_d = timed(lambda: on_lambda_boundary(p), args.repeats)
    print(f"  find_boundary alone      : median {med_b:.3f} s, min {min_b:.3f} s")
    print(f"  tj.criticality           : median {med_c:.3f} s, min {min_c:.3f} s "
          f"({med_c / med_b:.2f}x the boundary solve alone)")
    print(f"  criticality_at(lambda_crit): median {med_d:.3f} s, min {min_d:.3f} s")
    ok = np.asarray(c.flag) == 0
    print(f"  Hopf flag OK at {ok.mean():.1%} of the points; supercritical at "
          f"{np.asarray(c.supercritical)[ok].mean():.1%}")
    np.testing.assert_allclose(np.asarray(c.l1), np.asarray(d.l1), rtol=1e-8)
    rng = np.random.default_rng(0)
    idx = rng.choice(args.n, 20, replace=False)

    def x0(a):
        e = tj.equilibrium(a)
        return jnp.stack([e.X, e.Z, jnp.zeros_like(e.X), jnp.zeros_like(e.X)])

    def analytic(q, v):  # the state matrix of Eqs. (15)-(16) instead of the autodiff Jacobian
        q = q.replace(lam=v)
        return tj.hopf_coefficients(lambda x: tj.vector_field(0.0, x, q), x0(q), tj.state_matrix(q)).l1

    ref = jax.jit(jax.vmap(analytic))
    sub = tj.Params.paper(ea_m=ea[idx]).broadcast()
    r = np.asarray(ref(sub, c.value[idx]))
    err = np.max(np.abs(r - np.asarray(c.l1)[idx]) / np.abs(r))
    print(f"  l1 with the analytic state matrix (Eqs. 15-16) on 20 random points: max relative difference {err:.1e}")


if __name__ == "__main__":
    main()
