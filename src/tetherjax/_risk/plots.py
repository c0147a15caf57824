"""Pictures of a risk analysis: the histogram of the stability margin λ*/λ with the
boundary λ*/λ = 1 marked, and P(unstable) against a design input with its interval
band and the target.  matplotlib is imported inside the functions (Agg canvas, no
pyplot), so importing tetherjax stays light."""

from __future__ import annotations

from typing import Any

import numpy as np


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained", dpi=90)
    FigureCanvasAgg(fig)
    return fig


def axis_label(name: str) -> str:
    """``name (unit)`` for a Params field or System input, else the name."""
    from .._model.params import LONG_NAMES, UNITS
    from .._physics.system import INPUTS

    base = name.split(".", 1)[0]
    if "." not in name and base in UNITS:
        return f"{LONG_NAMES[base]} ({UNITS[base]})"
    if "." not in name and base in INPUTS:
        return f"{INPUTS[base][1]} ({INPUTS[base][0]})"
    return name


def plot_margin(r, path: Any = None, title: str = ""):
    """Histogram of log10(λ*/λ) over all samples (weighted for importance sampling),
    unstable side (λ*/λ < 1) shaded, the boundary drawn; returns the Figure."""
    fig = _figure(6.0, 3.6)
    ax = fig.add_subplot()
    edges = 10.0 ** r.histogram_edges
    h = np.asarray(r.histogram[1:-2])
    widths = np.diff(r.histogram_edges)
    density = h / widths
    centres = 0.5 * (r.histogram_edges[1:] + r.histogram_edges[:-1])
    unstable = centres < 0
    ax.bar(edges[:-1][~unstable], density[~unstable], width=np.diff(edges)[~unstable],
           align="edge", color="tab:blue", label="stable (λ < λ*)")
    ax.bar(edges[:-1][unstable], density[unstable], width=np.diff(edges)[unstable],
           align="edge", color="tab:red", label="unstable (λ > λ*)")
    ax.axvline(1.0, color="k", lw=1.2, ls="--", label="boundary λ*/λ = 1")
    nz = np.nonzero(h)[0]
    if nz.size:
        ax.set_xlim(edges[max(nz[0] - 2, 0)], edges[min(nz[-1] + 3, len(edges) - 1)])
    ax.set_xscale("log")
    ax.set_xlabel("stability margin λ*/λ")
    ax.set_ylabel("probability density per decade")
    lo, hi = r.interval
    ax.set_title(f"{title}\nP(unstable) = {r.probability:.3g} [{lo:.3g}, {hi:.3g}] "
                 f"({r.confidence:.0%} {r.interval_method}), n = {r.samples:,}", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    if path is not None:
        fig.savefig(path)
    return fig


def plot_design_curve(curve, design, spec: dict | None, path: Any = None, title: str = "",
                      confidence: float = 0.95, samples: int = 10**6):
    """P(unstable) against the design input, its interval band, the target and the
    design answer; log axes where the values allow.  Returns the Figure."""
    fig = _figure(6.0, 3.6)
    ax = fig.add_subplot()
    x = curve["values"]
    floor = 0.3 / samples  # P = 0 (no unstable sample) is drawn at the plot's floor
    p = np.maximum(curve["probability"], floor)
    ax.fill_between(x, np.maximum(curve["low"], floor), np.maximum(curve["high"], floor),
                    color="tab:blue", alpha=0.25, label=f"{confidence:.0%} interval")
    ax.plot(x, p, "o-", color="tab:blue", ms=3, label="P(unstable)")
    name = spec["name"] if spec else "design input"
    if spec is not None:
        ax.axhline(spec["target"], color="tab:red", ls=":", label=f"target {spec['target']:g}")
    if design is not None:
        ax.axvline(design.value, color="k", ls="--",
                   label=f"{design.name} = {design.value:.4g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylim(bottom=floor)
    ax.set_xlabel(axis_label(name))
    ax.set_ylabel("P(unstable)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    if path is not None:
        fig.savefig(path)
    return fig
