"""Criticality maps as xarray Datasets (NetCDF) and PNG figures; the shell around
``tetherjax._criticality.map`` (xarray and matplotlib are imported lazily)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .._model.params import UNITS


def criticality_dataset(m, x: str, y: str, fixed: dict[str, float]):
    """The :class:`~tetherjax._criticality.map.CriticalityMap` ``m`` as an xarray
    Dataset (dims y, x); Bautin points as a separate dimension."""
    import xarray as xr

    from .. import __version__

    c = m.criticality
    lam = np.asarray(c.value)
    k = np.asarray(c.amplitude_coefficient)
    per_delta = k * np.sqrt(lam)[..., None]  # amplitude at δ: per_delta · sqrt(δ)
    dims = (y, x)
    data = {
        "l1": (dims, np.asarray(c.l1), {"units": "1/m^2", "long_name": "first Lyapunov coefficient on lambda*",
                                        "convention": "Kuznetsov; <q,q> = <p,q> = 1 over state (X, Z, Xdot, Zdot) in SI; < 0 supercritical"}),
        "lambda_crit": (dims, lam, {"units": UNITS["lam"], "long_name": "exact critical density gradient"}),
        "supercritical": (dims, np.asarray(c.supercritical), {"long_name": "l1 < 0: stable small cycle past lambda* (benign)"}),
        "omega": (dims, np.asarray(c.omega), {"units": "rad/s", "long_name": "frequency at the Hopf point"}),
        "transversality": (dims, np.asarray(c.transversality), {"units": "(1/s)/(1/m)", "long_name": "d Re s / d lambda"}),
        "x_amplitude_per_sqrt_delta": (dims, per_delta[..., 0], {"units": "m", "long_name": "cycle amplitude of x / sqrt(|delta|), delta = (lambda - lambda*)/lambda*"}),
        "z_amplitude_per_sqrt_delta": (dims, per_delta[..., 1], {"units": "m", "long_name": "cycle amplitude of z / sqrt(|delta|)"}),
        "flag": (dims, np.asarray(c.flag), {"long_name": "CriticalityFlag: 0 ok, 4 no steady state, 6 not a Hopf point"}),
        "bautin_" + x: (("bautin",), m.bautin_x, {"units": UNITS[x]}),
        "bautin_" + y: (("bautin",), m.bautin_y, {"units": UNITS[y], "long_name": "l1 = 0 (Bautin point), root solve"}),
        "bautin_l1": (("bautin",), m.bautin_l1, {"units": "1/m^2", "long_name": "l1 at the Bautin point (residual)"}),
    }
    coords = {x: (x, m.x, {"units": UNITS[x]}), y: (y, m.y, {"units": UNITS[y]})}
    attrs = {f"fixed_{k_}": float(v) for k_, v in fixed.items()}
    attrs["tetherjax_version"] = __version__
    return xr.Dataset(data, coords=coords, attrs=attrs)


def plot_criticality(ds, x: str, y: str, path: Any = None, mark: tuple | None = None):
    """Map of l1 along λ* (symmetric-log colours: blue supercritical, red subcritical),
    Bautin points (l1 = 0) drawn as black dots, and an optional point ``mark`` =
    (x, y, label) drawn as a star; returns the Figure, written to ``path``."""
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import SymLogNorm

    l1 = ds["l1"].values
    finite = np.abs(l1[np.isfinite(l1)])
    lin = float(np.nanpercentile(finite, 5)) if finite.size else 1e-15
    vmax = float(np.nanmax(finite)) if finite.size else 1e-12
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    mesh = ax.pcolormesh(ds[x].values, ds[y].values, l1, cmap="RdBu_r", shading="auto",
                         norm=SymLogNorm(linthresh=lin, vmin=-vmax, vmax=vmax))
    fig.colorbar(mesh, ax=ax, label="l1 on λ* (1/m²); < 0 supercritical")
    try:
        ax.contour(ds[x].values, ds[y].values, np.where(np.isfinite(l1), l1, np.nan), levels=[0.0],
                   colors="k", linewidths=0.6)
    except (ValueError, TypeError):  # no zero level in the data
        pass
    bx, by = ds["bautin_" + x].values, ds["bautin_" + y].values
    ax.plot(bx, by, "k.", ms=4, label=f"Bautin points (l1 = 0), {bx.size} solved")
    if mark is not None:
        ax.plot([mark[0]], [mark[1]], "*", color="gold", mec="k", ms=12, label=mark[2])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"{x} ({UNITS[x]})")
    ax.set_ylabel(f"{y} ({UNITS[y]})")
    ax.set_title("Hopf criticality along the exact boundary λ*: blue benign, red dangerous", fontsize=9)
    if bx.size or mark is not None:
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=80)
    return fig
