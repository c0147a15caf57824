"""How the tether's own mass and drag move the Note's boundary: λ*(EA/m) of the bead
tether (``tetherjax.models.beads(n)``) for several numbers of segments, beside the
Note's massless tether, and the convergence of λ* with n at the Note's EA/m.

    python docs/flexible_tether.py [-o OUT] [--segments 1,4,16,64] [--points 13]

Writes OUT/flexible-tether.png (λ* against EA/m, two panels: the tether's mass alone,
then its mass and drag), OUT/flexible-tether.csv (every λ*) and
OUT/flexible-tether-convergence.csv, and prints both tables with the time each n
took.  λ* is ``beads(n).find_boundary(p, "lam", 1e-7, 1e-3)``: the sign change of the
growth rate's test function, solved to round-off with implicit gradients (a Hopf
crossing; NaN where the solve has no answer: with the tether's mass alone its string
modes are undamped, their real parts at the round-off of the spectrum, and past 16
segments their sign carries no information).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import tetherjax as tj
from tetherjax.models import beads

CASES = {"mass only": {"rho_cdd_m": 0.0}, "mass and drag": {}}
"""The tether's load: its own mass (m_t/m = 0.33) without and with its drag
(ρ_s C_D,t d/m = 2.4e-13 1/m², the defaults of :data:`tetherjax.models.beads.TETHER`)."""

LAM_BRACKET = (1e-7, 1e-3)
"""λ (1/m) searched for the boundary."""


def lambda_star(n: int, ea_m: np.ndarray, **values: float) -> np.ndarray:
    """λ* (1/m) of the n-segment tether at each EA/m (N/kg per unit strain), the
    Note's other values."""
    m = beads(n)
    q = m.params(ea_m=jnp.asarray(ea_m), **values)
    return np.asarray(m.find_boundary(q, "lam", *LAM_BRACKET).value)


def run(out: Path, segments: list[int], points: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    base = float(tj.Params.paper().ea_m)
    ea_m = base * np.logspace(-1.0, 1.0, points)  # an odd count has the Note's EA/m in the middle
    note = np.asarray(tj.lambda_crit(tj.Params.paper(ea_m=jnp.asarray(ea_m))))
    curves: dict[tuple[str, int], np.ndarray] = {}
    print(f"λ* (1/m) at {points} values of EA/m in [{ea_m[0]:g}, {ea_m[-1]:g}] N/kg")
    for n in segments:
        t = time.perf_counter()
        for case, values in CASES.items():
            curves[case, n] = lambda_star(n, ea_m, **values)
        print(f"  n = {n:>3} ({4 * n:>3} states): {time.perf_counter() - t:6.1f} s", flush=True)
    with open(out / "flexible-tether.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["ea_m", "note", *(f"{case} n={n}" for case in CASES for n in segments)])
        for i, e in enumerate(ea_m):
            w.writerow([f"{e:.6g}", f"{note[i]:.6e}", *(f"{curves[case, n][i]:.6e}" for case in CASES for n in segments)])

    # Convergence at the Note's EA/m (the middle of the axis): for a second-order
    # discretisation of the tether the changes shrink by ~16 per 4x segments.
    mid = points // 2
    base = float(ea_m[mid])
    rows = []
    for case in CASES:
        values_n = [float(curves[case, n][mid]) for n in segments]
        for i, n in enumerate(segments):
            step = values_n[i] - values_n[i - 1] if i else float("nan")
            prev = values_n[i - 1] - values_n[i - 2] if i > 1 else float("nan")
            rows.append((case, n, 4 * n, values_n[i], step, prev / step if i > 1 else float("nan")))
    with open(out / "flexible-tether-convergence.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["case", "segments", "states", "lambda_star", "change", "previous_change_over_change"])
        w.writerows(rows)
    print(f"\nconvergence at EA/m = {base:g} N/kg (the Note's massless tether: "
          f"λ* = {float(tj.lambda_crit(tj.Params.paper())):.5e} 1/m)")
    print(f"{'case':<14} {'n':>3} {'states':>6} {'λ* (1/m)':>12} {'change':>11} {'ratio':>6}")
    for case, n, states, lam, step, ratio in rows:
        print(f"{case:<14} {n:>3} {states:>6} {lam:>12.5e} {step:>11.3e} {ratio:>6.2f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True, constrained_layout=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, len(segments)))
    for ax, case in zip(axes, CASES):
        ax.loglog(ea_m, note, "k--", lw=1.2, label="the Note (massless tether)")
        missing = []
        for colour, n in zip(colours, segments):
            if not np.isfinite(curves[case, n]).any():
                missing.append(n)  # no answer at any EA/m: nothing to draw
                continue
            ax.loglog(ea_m, curves[case, n], "-o", ms=3, color=colour, label=f"{n} segment{'s' * (n > 1)} ({4 * n} states)")
        if missing:
            ax.text(0.03, 0.97, f"no answer (NaN) for {', '.join(map(str, missing))} segments",
                    transform=ax.transAxes, va="top", fontsize=8)
        ax.set_title(f"tether's {case}")
        ax.set_xlabel("EA/m (N/kg)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("λ* (1/m): stable below")
    for ax in axes:
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle("The Note's boundary with a flexible tether of m_t/m = 0.33 (the Note's other values)")
    fig.savefig(out / "flexible-tether.png", dpi=110)
    print(f"\nwrote {out / 'flexible-tether.png'}, {out / 'flexible-tether.csv'}, {out / 'flexible-tether-convergence.csv'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="flexible-tether", help="output folder")
    parser.add_argument("--segments", default="1,4,16,64", help="numbers of segments, comma-separated")
    parser.add_argument("--points", type=int, default=13, help="values of EA/m (odd: the Note's in the middle)")
    parser.add_argument("--docs", action="store_true", help="(the docs build's call; no other effect)")
    args = parser.parse_args()
    try:
        segments = sorted({int(s) for s in args.segments.split(",")})
    except ValueError:
        parser.error(f"--segments {args.segments!r}: give positive integers, comma-separated")
    if not segments or segments[0] < 1 or args.points < 3 or args.points % 2 == 0:
        parser.error("--segments needs positive integers and --points an odd number, at least 3")
    run(Path(args.out), segments, args.points)


if __name__ == "__main__":
    main()
