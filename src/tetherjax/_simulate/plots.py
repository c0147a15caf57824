"""Pictures of a nonlinear run: the locus of the subsatellite in the (z, x) plane beside
the eigenvector's (the Note's Fig. 2, "a growing, slender ellipse"), and the mode
amplitude on a log scale with the linear prediction drawn over it.

matplotlib is imported inside the functions (object-oriented API with the Agg canvas,
no pyplot and no global backend switch), so importing tetherjax stays fast.  The
functions take plain NumPy arrays so that what a picture shows can be tested.
"""

from __future__ import annotations

import os

import math

import numpy as np


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _length_unit(values: np.ndarray) -> tuple[float, str]:
    """Metres, or kilometres once the motion exceeds 5 km."""
    big = np.nanmax(np.abs(values)) if np.any(np.isfinite(values)) else 0.0
    return (1e3, "km") if big > 5e3 else (1.0, "m")


def _orbits(ts: np.ndarray, omega: float) -> np.ndarray:
    return np.asarray(ts) * omega / (2.0 * math.pi)


def _locus_panel(ax, dev, orbits, keep, scale, unit, norm, label):
    from matplotlib.collections import LineCollection

    z = dev[keep, 1] / scale
    x = dev[keep, 0] / scale
    pts = np.stack([z, x], axis=-1)
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    lc = LineCollection(segs, cmap="viridis", norm=norm, linewidths=0.8)
    lc.set_array(orbits[keep][:-1])
    ax.add_collection(lc)
    ax.plot([0.0], [0.0], marker="+", color="k", markersize=10, ls="none", label="steady state")
    if keep.any():
        ax.plot([z[0]], [x[0]], marker="o", color="tab:red", markersize=4, ls="none",
                label="start")
    ax.set_title(label, fontsize=10)
    ax.set_xlabel(f"z = Z - Z_s, along-track ({unit})")
    ax.set_ylabel(f"x = X - X_s, up ({unit})")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.autoscale_view()
    # Equal scale: the ellipse's slenderness is the point of the Note's Fig. 2.
    ax.set_aspect("equal", adjustable="box")
    return lc


def plot_locus(ts, deviation, linear, *, omega: float, t_window: float = math.nan,
               title: str = "", path=None):
    """The path of the subsatellite about its steady position in the (z, x) plane
    (z along-track, x up), coloured by time: from the nonlinear run (left) and from the
    linear motion (right; the eigenvector's, :func:`tetherjax.linear_response`).

    Args:
        ts: times (s), shape (n,).
        deviation: nonlinear deviation (x, z, ẋ, ż), shape (n, 4) (NaN after a stop).
        linear: linear deviation at the same times, shape (n, 4).
        omega: orbital rate ω (1/s), for the time axis in orbits.
        t_window: if finite, a second row shows only t <= t_window (s), e.g. the part of
            a long run before it leaves the linear regime, where the two should agree.
        title: figure title.
        path: if given, the PNG is written there.

    Returns:
        The matplotlib Figure.
    """
    from matplotlib.colors import Normalize

    ts = np.asarray(ts)
    deviation = np.asarray(deviation)
    linear = np.asarray(linear)
    finite = np.isfinite(deviation[:, 0])
    orbits = _orbits(ts, omega)
    last = orbits[finite][-1] if finite.any() else orbits[-1]
    norm = Normalize(orbits[0], last)
    rows = [(finite, "")]
    if math.isfinite(t_window):
        window_orbits = t_window * omega / (2 * math.pi)
        rows.append((finite & (ts <= t_window), f", t <= {window_orbits:.1f} orbits"))
    fig = _figure(11.0, 4.6 * len(rows))
    axes = np.atleast_2d(fig.subplots(len(rows), 2))
    for row, (keep, suffix) in zip(axes, rows):
        scale, unit = _length_unit(np.concatenate([deviation[keep, :2], linear[keep, :2]]))
        lc = _locus_panel(row[0], deviation, orbits, keep, scale, unit, norm,
                          "nonlinear equations (1)-(8)" + suffix)
        _locus_panel(row[1], linear, orbits, keep, scale, unit, norm,
                     "linear theory, eigenvector motion (15)-(16)" + suffix)
        row[1].sharex(row[0])
        row[1].sharey(row[0])
        row[0].autoscale()
    fig.colorbar(lc, ax=axes, label="time (orbits)", shrink=0.9)
    fig.suptitle(
        (title + "\n" if title else "")
        + "locus of the subsatellite about its steady position (both axes to the same scale)",
        fontsize=10,
    )
    if path is not None:
        from .._output.atomic import atomic_output

        if not isinstance(path, (str, os.PathLike)):  # a file object: written directly
            fig.savefig(path, dpi=120)
        else:
            with atomic_output(path) as tmp:
                fig.savefig(tmp, dpi=120)
    return fig


def plot_amplitude(
    ts,
    amplitude,
    predicted,
    local_rate,
    linear_rate: float,
    *,
    omega: float,
    distance=None,
    smoothed=None,
    t_departure: float = math.nan,
    t_slack: float = math.nan,
    tolerance: float = 0.1,
    title: str = "",
    path=None,
):
    """Mode amplitude against time on a log scale, the linear prediction over it, and
    below it the local growth rate against the linear Re s with a ±``tolerance`` band.

    Args:
        ts: times (s), shape (n,).
        amplitude: nonlinear mode amplitude (m), shape (n,).
        predicted: linear prediction a0 exp(Re s t) (m), shape (n,).
        local_rate: local growth rate (1/s), shape (n,) (NaN where not fitted).
        linear_rate: Re s of the mode (1/s).
        omega: orbital rate ω (1/s), for the time axis in orbits.
        distance: optional distance sqrt(x² + z²) from the steady position (m), drawn
            thin (it oscillates twice a period on the slender ellipse).
        smoothed: optional period-averaged mode amplitude (m), drawn dotted.
        t_departure: time (s) the local rate leaves the band, marked if finite.
        t_slack: time (s) the tether went slack, marked if finite.
        tolerance: half-width of the band, relative.
        title: figure title.
        path: if given, the PNG is written there.

    Returns:
        The matplotlib Figure.
    """
    orbits = _orbits(ts, omega)
    fig = _figure(9.0, 7.0)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[2.0, 1.0])
    if distance is not None:
        top.semilogy(orbits, distance, color="0.65", lw=0.6, label="distance √(x² + z²)")
    top.semilogy(orbits, amplitude, color="tab:blue", lw=1.6, label="nonlinear: mode amplitude")
    if smoothed is not None:
        top.semilogy(orbits, smoothed, color="navy", lw=1.0, ls=":",
                     label="nonlinear: mode amplitude, averaged over a period")
    top.semilogy(
        orbits, predicted, color="tab:red", ls="--", lw=1.4,
        label=f"linear: a0 exp(Re s t), Re s = {linear_rate + 0.0:.4g} 1/s",
    )
    bottom.plot(orbits, local_rate, color="tab:blue", lw=1.4, label="nonlinear: local rate")
    bottom.axhline(linear_rate, color="tab:red", ls="--", lw=1.4, label="linear Re s")
    lo, hi = sorted((linear_rate * (1 - tolerance), linear_rate * (1 + tolerance)))
    bottom.axhspan(lo, hi, color="tab:red", alpha=0.12, label=f"±{tolerance:.0%}")
    for t_mark, text, color in (
        (t_departure, f"rate off by >{tolerance:.0%}", "tab:orange"),
        (t_slack, "tether slack (l = l0)", "k"),
    ):
        if math.isfinite(t_mark):
            for ax in (top, bottom):
                ax.axvline(t_mark * omega / (2 * math.pi), color=color, ls=":", lw=1.4,
                           label=text if ax is top else None)
    finite = np.asarray(local_rate)[np.isfinite(local_rate)]
    span = abs(linear_rate) or (float(np.max(np.abs(finite))) if finite.size else 0.0) or 1e-6
    bottom.set_ylim(linear_rate - 1.5 * span, linear_rate + 1.5 * span)
    amp = np.asarray(amplitude, dtype=float)
    amp = amp[np.isfinite(amp) & (amp > 0)]
    if amp.size and amp.max() / amp.min() < 10.0:
        # A slow change (a stable case decays by a few per cent) vanishes on a log
        # scale; a linear one, zoomed on the amplitude, shows it.
        top.set_yscale("linear")
        pad = 0.15 * (amp.max() - amp.min()) or 0.05 * amp.max()
        top.set_ylim(amp.min() - pad, amp.max() + pad)
        change = amp[-1] / amp[0] - 1.0
        top.annotate(f"linear scale: the amplitude changes by {change:+.1%} over the run",
                     (0.01, 0.03), xycoords="axes fraction", fontsize=8, color="0.3")
    top.set_ylabel("amplitude, semi-major axis (m)")
    bottom.set_ylabel("growth rate (1/s)")
    bottom.set_xlabel(f"time (orbits; one orbit 2π/ω = {2 * math.pi / omega:.0f} s)")
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    top.set_title(
        (title + "\n" if title else "") + "growth of the swinging: nonlinear run vs linear theory",
        fontsize=10,
    )
    if path is not None:
        from .._output.atomic import atomic_output

        if not isinstance(path, (str, os.PathLike)):  # a file object: written directly
            fig.savefig(path, dpi=120)
        else:
            with atomic_output(path) as tmp:
                fig.savefig(tmp, dpi=120)
    return fig
