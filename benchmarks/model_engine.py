"""The generic engine's speed on the Note beside the fast path, in the same run, and
their agreement on many random points (issue 17).

    PYTHONPATH=src python benchmarks/model_engine.py [N]      (default N = 100000)

Generic = tetherjax.models.note_newton: the Note's equations alone (Newton steady
state from a perturbed guess, autodiff Jacobian, principal-minor polynomial, Aberth
roots, Liénard-Chipart); declared = tetherjax.models.note (closed-form steady state);
fast = tj.Params & co.  Each kernel is compiled first, then timed (best of 3,
block_until_ready).  Timings on a shared machine are noisy; the ratios matter.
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


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
