"""``tetherjax criticality``: is the onset of instability past λ* benign?  The first
Lyapunov coefficient along the exact boundary over the (ρ_s C_D S/m, EA/m) plane, with
the Bautin points, to NetCDF and PNG; or at one point (``--point``)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from .main import CLIError

def _point(args) -> int:
    from .._criticality.map import on_lambda_boundary
    from .main import params_from_args

    from .._output.progress import Progress

    p = params_from_args(args, lam=1e-5)
    with Progress("criticality", quiet=args.quiet or args.json).stage("l1 on λ* (compiling first)"):
        c = on_lambda_boundary(p)
    if int(c.flag) != 0:
        raise CLIError(f"no Hopf point on λ* at these parameters (flag {int(c.flag)})")
    lam = float(c.value)
    k = [float(v) * math.sqrt(lam) for v in c.amplitude_coefficient[:2]]
    out = {
        "lambda_crit": lam, "l1": float(c.l1), "supercritical": bool(c.supercritical),
        "omega": float(c.omega), "period_s": float(c.period), "transversality": float(c.transversality),
        "cycle_side": "above lambda*" if float(c.cycle_side) > 0 else "below lambda*",
        "x_amplitude_per_sqrt_delta_m": k[0], "z_amplitude_per_sqrt_delta_m": k[1],
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    kind = "supercritical (benign)" if out["supercritical"] else "subcritical (dangerous)"
    print(f"Hopf point at λ* = {lam:.6e} 1/m: l1 = {out['l1']:.4e} 1/m², {kind}")
    print(f"  ω0 = {out['omega']:.6e} rad/s (period {out['period_s']:.1f} s), d Re s/dλ = {out['transversality']:.4e} m/s")
    what = "stable cycle past" if out["supercritical"] else "UNSTABLE cycle below"
    print(f"  {what} λ*: amplitude x ≈ {k[0]:.4g} m · sqrt|δ|, z ≈ {k[1]:.4g} m · sqrt|δ|, δ = (λ − λ*)/λ*")
    return 0


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .._criticality.map import criticality_map
    from .._model.params import PAPER, Params
    from .._output.criticality import criticality_dataset, plot_criticality

    if args.point:
        return _point(args)
    from .._output.atomic import atomic_output, check_writable_folder, write_netcdf_atomically
    from .._output.progress import Progress

    out = Path(args.output)
    check_writable_folder(out, "-o/--output")  # before the map is computed
    fixed = {f: float(getattr(args, f, PAPER[f])) for f in ("radius", "omega", "omega_earth", "l0")}
    rx, ry = args.rho_range, args.ea_range
    xv = np.geomspace(rx[0], rx[1], rx[2])
    yv = np.geomspace(ry[0], ry[1], ry[2])
    import jax.numpy as jnp

    p = Params(lam=jnp.float64(1e-5), ea_m=jnp.float64(20.0), rho_cds_m=jnp.float64(2e-9),
               **{k: jnp.float64(v) for k, v in fixed.items()})
    progress = Progress("criticality", quiet=args.quiet or args.json)
    with progress.stage(f"l1 on λ* at {xv.size * yv.size:,} points and the Bautin points "
                        "(compiling first)"):
        m = criticality_map(p, "rho_cds_m", xv, "ea_m", yv, client=args.scheduler)
    ds = criticality_dataset(m, "rho_cds_m", "ea_m", fixed)
    with progress.stage(f"writing {out / 'criticality.nc'} and the map"):
        write_netcdf_atomically(ds, out / "criticality.nc")
        note = (PAPER["rho_cds_m"], PAPER["ea_m"])
        inside = xv[0] <= note[0] <= xv[-1] and yv[0] <= note[1] <= yv[-1]
        mark = (*note, "the Note's example (subcritical)") if inside else None
        with atomic_output(out / "criticality.png") as tmp:
            plot_criticality(ds, "rho_cds_m", "ea_m", tmp, mark=mark)
    l1 = ds["l1"].values
    ok = np.isfinite(l1)
    summary = {
        "points": int(l1.size), "hopf_points": int(ok.sum()),
        "supercritical_fraction": float((l1[ok] < 0).mean()) if ok.any() else math.nan,
        "bautin_points": [[float(a), float(b)] for a, b in zip(m.bautin_x, m.bautin_y)],
        "files": [str(out / "criticality.nc"), str(out / "criticality.png")],
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"criticality on λ*: {summary['points']} points (rho_cds_m {rx[2]} × ea_m {ry[2]}), "
          f"Hopf point at {summary['hopf_points']}, supercritical at {summary['supercritical_fraction']:.1%} of them")
    print(f"  {len(m.bautin_x)} Bautin points (l1 = 0) solved; wrote {out / 'criticality.nc'} and {out / 'criticality.png'}")
    return 0
