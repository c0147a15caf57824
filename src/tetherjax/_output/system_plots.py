"""Figures of physical sweeps: stability, λ against λ*, growth rate and the critical
input against altitude (lines, one series per value of a second axis), or a map over
two physical axes with the stability boundary.  Drawn from the sweep's Dataset and its
parsed file (:class:`tetherjax._sweep.physical.Spec`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .._physics.system import INPUTS, NOTE_HARDWARE
from .units import ATMOSPHERE_UNITS

_DISPLAY = {
    "altitude": (1e3, "km"), "radius": (1e3, "km"), "sub_altitude": (1e3, "km"),
    "l0": (1e3, "km"), "drag_length": (1e3, "km"), "min_altitude": (1e3, "km"),
    "tether_diameter": (1e-3, "mm"), "youngs_modulus": (1e9, "GPa"), "ea": (1e3, "kN"),
}

_SYMBOL = {"ea": "EA", "tether_diameter": "d", "youngs_modulus": "E", "mass": "m",
           "l0": "l0", "area": "S", "cd": "C_D"}

_EXTRA_MEANING = {
    "preset": "solar-activity preset", "f107": "daily F10.7", "f107a": "81-day mean F10.7",
    "ap": "daily Ap index", "lat": "latitude", "lon": "longitude",
    "rho0": "reference density ρ0", "scale_height": "scale height H",
    "h0": "reference altitude h0",
}


# --- plotting --------------------------------------------------------------------------


def _display(name: str) -> tuple[float, str]:
    if name in _DISPLAY:
        return _DISPLAY[name]
    unit = INPUTS[name][0] if name in INPUTS else ATMOSPHERE_UNITS.get(name, "")
    return 1.0, unit


def _label(name: str) -> str:
    scale, unit = _display(name)
    meaning = INPUTS[name][1] if name in INPUTS else _EXTRA_MEANING.get(name, name)
    return f"{meaning} ({unit})" if unit and unit != "1" else meaning


def plot(spec: Spec, ds, path: Path) -> Path:
    """Draw the sweep's figure (PNG) and return its path."""
    from matplotlib.figure import Figure

    if spec.plot["kind"] == "lines":
        fig = _plot_lines(Figure, spec, ds)
    else:
        fig = _plot_map(Figure, spec, ds)
    from .atomic import atomic_output

    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    return path


def _hue_series(spec: Spec, ds):
    x = spec.plot["x"]
    hue = spec.plot.get("hue")
    if hue is None:
        return [(None, ds)]
    return [(str(v.values) if hue == "preset" else f"{hue} = {_fmt(hue, float(v))}",
             ds.sel({hue: v})) for v in ds[hue]]


def _fmt(name: str, value: float) -> str:
    scale, unit = _display(name)
    return f"{value / scale:g} {unit}".strip()


def _title(spec: Spec, ds) -> str:
    atm = ("NRLMSIS 2.1" if spec.model == "msis" else "exponential atmosphere")
    if spec.model == "msis" and "preset" in spec.atmosphere:
        atm += f", {spec.atmosphere['preset']}"
    return f"{spec.name}: {atm}" + (f"\n{spec.description}" if spec.description else "")


def _plot_lines(Figure, spec: Spec, ds):
    panels = spec.plot["panels"]
    x = spec.plot["x"]
    xs, _ = _display(x)
    heights = [0.5 if p == "stable" else 1.0 for p in panels]
    fig = Figure(figsize=(8.0, 1.2 + 2.3 * sum(heights)), layout="constrained")
    axs = fig.subplots(len(panels), 1, sharex=True, squeeze=False,
                       gridspec_kw={"height_ratios": heights})[:, 0]
    series = _hue_series(spec, ds)
    colors = [f"C{i}" for i in range(len(series))]
    # Series often coincide (low down, every activity level gives the same λ* and
    # altitude): decreasing widths and their own markers keep every one visible.
    n = len(series)
    styles = [dict(lw=1.2 + 2.4 * (n - 1 - k) / max(n - 1, 1), marker="os^dv<>"[k % 7],
                   markevery=(k * 3, 12), markersize=4, alpha=0.9) for k in range(n)]
    for ax, panel in zip(axs, panels):
        if panel == "stable":
            _panel_stable(ax, series, x, xs)
            continue
        for (label, sub), color, st in zip(series, colors, styles):
            xv = sub[x].values / xs
            if panel == "lam":
                ax.plot(xv, sub["lam"].values, color=color, label=label, **st)
                ax.plot(xv, sub["lambda_crit"].values, color=color, ls="--", **st)
            elif panel == "growth_rate":
                _growth_lines(ax, xv, sub["growth_rate"].values, color, label, st)
            elif panel == "critical":
                name = spec.stabilise["input"]
                scale, _ = _display(name)
                ax.plot(xv, sub[f"{name}_crit"].values / scale, color=color, label=label, **st)
            elif panel == "sub_altitude":
                ax.plot(xv, sub["sub_altitude"].values / 1e3, color=color, label=label, **st)
            elif panel == "rho_cds_m":
                ax.plot(xv, sub["rho_cds_m"].values, color=color, label=label, **st)
        if n > 1 and panel in ("lam", "sub_altitude", "critical"):
            ax.annotate("where the curves overlap, the series agree (widths and markers "
                        "tell them apart)", (0.01, 0.02), xycoords="axes fraction",
                        fontsize=7, color="0.3")
        _decorate(ax, panel, spec, ds, series)
    axs[-1].set_xlabel(_label(x))
    fig.suptitle(_title(spec, ds), fontsize=10)
    return fig


def _growth_lines(ax, xv, g, color, label, style):
    """|growth rate| on a log scale, solid where the swinging grows (> 0), dashed where
    it decays (< 0): the sign is in the line style, never hidden in a linear band."""
    grows = np.where(g > 0, np.abs(g), np.nan)
    decays = np.where(g < 0, np.abs(g), np.nan)
    # Join the two pieces where the sign changes, so each curve is continuous.
    change = np.flatnonzero(np.diff(np.sign(g)) != 0)
    for i in change:
        grows[i + 1] = grows[i + 1] if g[i + 1] > 0 else np.abs(g[i + 1])
        decays[i] = decays[i] if g[i] < 0 else np.abs(g[i])
    ax.plot(xv, grows, color=color, label=label, **style)
    ax.plot(xv, decays, color=color, ls="--", **{**style, "marker": None})


def _panel_stable(ax, series, x, xs):
    """One row per hue value: green where stable, red where unstable, grey where no
    operating point exists."""
    from matplotlib.patches import Patch

    for row, (label, sub) in enumerate(series):
        xv = sub[x].values / xs
        edges = _cell_edges(xv)
        stable = sub["stable"].values
        valid = sub["valid"].values
        color = np.where(~valid, "0.75", np.where(stable, "tab:green", "tab:red"))
        for i in range(xv.size):
            ax.fill_between([edges[i], edges[i + 1]], row - 0.4, row + 0.4, color=color[i],
                            lw=0)
    ax.set_yticks(range(len(series)))
    ax.set_yticklabels([label or "" for label, _ in series])
    ax.set_ylim(-0.6, len(series) - 0.4)
    ax.legend(handles=[Patch(color="tab:green", label="stable"),
                       Patch(color="tab:red", label="unstable"),
                       Patch(color="0.75", label="no operating point")],
              loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    ax.set_title("stability of the in-plane swinging (exact Routh-Hurwitz)", fontsize=9)


def _cell_edges(x: np.ndarray) -> np.ndarray:
    if x.size == 1:
        return np.array([x[0] - 0.5, x[0] + 0.5])
    mid = 0.5 * (x[1:] + x[:-1])
    return np.concatenate([[x[0] - (mid[0] - x[0])], mid, [x[-1] + (x[-1] - mid[-1])]])


def _decorate(ax, panel, spec: Spec, ds, series):
    if panel == "lam":
        from matplotlib.lines import Line2D

        ax.set_yscale("log")
        handles, labels = ax.get_legend_handles_labels()
        handles += [Line2D([], [], color="k", label="λ at the subsatellite"),
                    Line2D([], [], color="k", ls="--", label="λ* (exact)")]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8,
                  frameon=False)
        ax.set_ylabel("λ = -d ln ρ/dh (1/m)")
        ax.set_title("λ at the subsatellite (solid) vs exact critical λ* (dashed): "
                     "unstable where solid > dashed", fontsize=9)
    elif panel == "growth_rate":
        from matplotlib.lines import Line2D

        g = np.abs(ds["growth_rate"].values)
        g = g[np.isfinite(g) & (g > 0)]
        ax.set_yscale("log")
        for rate, text in ((1.0 / 86400.0, "e-folding in 1 day"),
                           (1.0 / 3.15576e7, "e-folding in 1 year")):
            if g.size and g.min() < rate < g.max():
                ax.axhline(rate, color="0.4", ls=":", lw=0.9)
                ax.annotate(text, (0.99, rate), xycoords=("axes fraction", "data"),
                            ha="right", va="bottom", fontsize=7, color="0.3")
        ax.set_ylabel("|growth rate| (1/s)")
        ax.set_title("|growth rate| of the least stable mode: solid = grows (unstable), "
                     "dashed = decays (stable)", fontsize=9)
        handles, labels = ax.get_legend_handles_labels()
        handles += [Line2D([], [], color="k", label="grows"),
                    Line2D([], [], color="k", ls="--", label="decays")]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8,
                  frameon=False)
    elif panel == "critical":
        name = spec.stabilise["input"]
        scale, unit = _display(name)
        ax.set_yscale("log")
        ax.set_ylabel(f"critical {_SYMBOL.get(name, name)} ({unit})")
        current = _current_value(spec, ds, name)
        swept = any(a.name == "mass" for a in spec.axes)
        mass = None if swept else spec.system.get("mass", NOTE_HARDWARE["mass"])
        if name == "ea" and mass is not None:
            m = float(mass)
            sec = ax.secondary_yaxis("right", functions=(lambda v: v * scale / m,
                                                         lambda v: v * m / scale))
            sec.set_ylabel("EA/m (N/kg)")
            from matplotlib.ticker import FuncFormatter

            sec.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            sec.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
        if current is not None:
            ax.axhline(current / scale, color="k", ls=":", lw=1.2,
                       label=f"this system: {current / scale:.3g} {unit}")
        above = bool(np.nanmean(ds[f"{name}_crit_stable_above"].values) > 0.5)
        ax.set_title(f"{INPUTS[name][1]} on the stability boundary: stable "
                     f"{'above' if above else 'below'} the curve", fontsize=9)
    elif panel == "sub_altitude":
        ax.set_ylabel("subsatellite altitude (km)")
    elif panel == "rho_cds_m":
        ax.set_yscale("log")
        ax.set_ylabel("ρ_s C_D S/m (1/m)")
        ax.axhline(2e-9, color="k", ls=":", lw=1.0, label="the Note: 2e-9")
    handles, labels = ax.get_legend_handles_labels()
    if handles and panel not in ("lam", "growth_rate"):
        shift = 1.13 if panel == "critical" and spec.stabilise["input"] == "ea" else 1.0
        ax.legend(loc="upper left", bbox_to_anchor=(shift, 1.0), fontsize=8, frameon=False)
    ax.grid(True, alpha=0.3)


def _current_value(spec: Spec, ds, name: str) -> float | None:
    if name in spec.system:
        return spec.system[name]
    if name in ds.data_vars and np.ndim(ds[name].values):
        vals = np.unique(ds[name].values[np.isfinite(ds[name].values)])
        return float(vals[0]) if vals.size == 1 else None
    if name in NOTE_HARDWARE and not _overridden(spec, name):
        return NOTE_HARDWARE[name]
    if name == "ea" and not _overridden(spec, "youngs_modulus"):
        return NOTE_HARDWARE["youngs_modulus"] * math.pi * NOTE_HARDWARE["tether_diameter"] ** 2 / 4
    return None


def _overridden(spec: Spec, name: str) -> bool:
    return name in spec.system or any(a.name == name for a in spec.axes)


def _plot_map(Figure, spec: Spec, ds):
    from matplotlib.colors import LogNorm, SymLogNorm
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    x, y, var = spec.plot["x"], spec.plot["y"], spec.plot["variable"]
    xs, _ = _display(x)
    ys, yunit = _display(y)
    sub = ds.transpose(y, x)
    xv, yv = sub[x].values / xs, sub[y].values / ys
    z = sub[var].values
    fig = Figure(figsize=(8.5, 5.8), layout="constrained")
    ax = fig.subplots()
    finite = z[np.isfinite(z)]
    if var in ("growth_rate", "margin"):
        # Growth rates span many decades (drag falls exponentially with altitude): a
        # symmetric-log colour scale shows their sign and their order of magnitude.
        mags = np.abs(finite[finite != 0])
        big = float(mags.max()) if mags.size else 1.0
        small = max(float(np.percentile(mags, 5)) if mags.size else big * 1e-6, big * 1e-9)
        norm = SymLogNorm(linthresh=small, vmin=-big, vmax=big, base=10)
        mesh = ax.pcolormesh(xv, yv, z, cmap="RdBu_r", norm=norm, shading="nearest")
    else:
        positive = finite[finite > 0]
        norm = LogNorm(positive.min(), positive.max()) if positive.size else None
        mesh = ax.pcolormesh(xv, yv, z, cmap="viridis", norm=norm, shading="nearest")
    units = {"growth_rate": "1/s", "lam": "1/m", "lambda_crit": "1/m", "rho_cds_m": "1/m",
             "sub_altitude": "m", "margin": "1/m"}
    bar = fig.colorbar(mesh, ax=ax, label=f"{ds[var].attrs.get('long_name', var)} "
                       f"({units[var]})" + (", red: grows" if var == "growth_rate" else ""))
    if isinstance(norm, SymLogNorm):
        top = math.floor(math.log10(norm.vmax))
        low = math.ceil(math.log10(norm.linthresh))
        pos = [10.0**k for k in range(top, low - 1, -2)]
        bar.set_ticks(sorted([-v for v in pos] + [0.0] + pos))
    handles: list[Any] = []
    labels: list[str] = []
    invalid = ~sub["valid"].values
    if invalid.any():
        ax.contourf(xv, yv, invalid.astype(float), levels=[0.5, 1.5], colors="0.8",
                    hatches=["//"])
        handles.append(Patch(facecolor="0.8", hatch="//"))
        labels.append("no operating point")
    # The boundary as the zero of the continuous margin λ* - λ (linear interpolation
    # between grid points), not the staircase of the boolean flag.
    margin = np.where(np.isfinite(sub["margin"].values), sub["margin"].values, np.nan)
    if np.nanmin(margin) < 0 < np.nanmax(margin):
        ax.contour(xv, yv, margin, levels=[0.0], colors="k", linewidths=2.4)
        handles.append(Line2D([], [], color="k", lw=2.4))
        labels.append("stability boundary λ = λ* (contour)")
    if spec.stabilise and spec.stabilise["input"] == y:
        crit = sub[f"{y}_crit"].values[0] / ys
        ax.plot(xv, crit, color="w", ls="--", lw=1.2)
        handles.append((Line2D([], [], color="k", lw=2.4),
                        Line2D([], [], color="w", ls="--", lw=1.2)))
        labels.append(f"critical {_SYMBOL.get(y, y)} by bisection (white dashes)")
    note = NOTE_HARDWARE.get(y)
    if y == "ea":
        note = 1e4
    if note is not None and yv.min() <= note / ys <= yv.max():
        ax.axhline(note / ys, color="k", ls=":", lw=1.2)
        handles.append(Line2D([], [], color="k", ls=":", lw=1.2))
        labels.append(f"the Note: {note / ys:g} {yunit}")
    if np.all(np.diff(yv) > 0) and yv[0] > 0 and yv[-1] / yv[0] > 8:
        ax.set_yscale("log")
        from matplotlib.ticker import FuncFormatter

        plain = FuncFormatter(lambda v, _: f"{v:g}")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
    from matplotlib.legend_handler import HandlerTuple

    ax.legend(handles, labels, loc="upper right", fontsize=8, framealpha=0.9,
              facecolor="0.8", handler_map={tuple: HandlerTuple(ndivide=None, pad=0)})
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))
    ax.set_title(_title(spec, ds), fontsize=10)
    return fig


