"""Stability maps: 2-D pictures of a sweep's Dataset, with the exact and the Eq. (21)
stability boundaries drawn over them.

matplotlib is imported inside the functions (``import tetherjax`` stays light) and used
through its object-oriented API on an Agg canvas, so plotting neither needs a display
nor changes the user's pyplot backend.

Every artist that carries data has a ``gid`` naming it (``"quantity"``, ``"invalid"``,
``"lambda_crit"``, ``"lambda_crit_approx"``, ``"stable_contour"``, ``"growth_contour"``,
``"approx_contour"``), so tests and users can find what a figure shows.
"""

from __future__ import annotations

import os

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .._model.params import FIELDS, UNITS
from .._sweep.engine import infer_spacing

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr
    from matplotlib.figure import Figure

MAX_PANELS = 6
"""Most panels (values of a third axis) one map shows."""

AXIS_LABELS: dict[str, str] = {
    "lam": r"density gradient $\lambda$ (1/m)",
    "ea_m": r"tether stiffness $EA/m$ (N/kg)",
    "rho_cds_m": r"drag parameter $\rho_s C_D S/m$ (1/m)",
    "radius": r"orbit radius $R$ (m)",
    "omega": r"orbital rate $\omega$ (1/s)",
    "omega_earth": r"Earth rotation rate $\Omega$ (1/s)",
    "l0": r"unstretched tether length $l_0$ (m)",
}

SYMBOLS: dict[str, str] = {
    "lam": r"$\lambda$",
    "ea_m": r"$EA/m$",
    "rho_cds_m": r"$\rho_s C_D S/m$",
    "radius": r"$R$",
    "omega": r"$\omega$",
    "omega_earth": r"$\Omega$",
    "l0": r"$l_0$",
}

QUANTITY_LABELS: dict[str, str] = {
    "growth_rate": "growth rate, max Re s (1/s)",
    "frequency": "frequency |Im s| of the least stable mode (rad/s)",
    "stable": "exact stability",
    "valid": "steady state exists",
    "lambda_crit": r"exact critical gradient $\lambda^*$ (1/m)",
    "lambda_crit_approx": r"Eq. (21) critical gradient (1/m)",
    "X": r"steady state $X_s$ (m)",
    "Z": r"steady state $Z_s$ (m)",
    "l": r"tether length $l_s$ (m)",
    "tension_m": r"tension $T_s/m$ (N/kg)",
    "strain": r"tether strain $\varepsilon$",
}

EXACT_LABEL = r"exact boundary $\lambda^*$ (Routh-Hurwitz)"
EXACT_CONTOUR_LABEL = "exact stability boundary (Routh-Hurwitz)"
GROWTH_CONTOUR_LABEL = "stability boundary (max Re s = 0, between grid points)"
APPROX_LABEL = "Eq. (21) approximation"
INVALID_LABEL = "no steady state (invalid)"
STABLE_COLOR = "#4393c3"
UNSTABLE_COLOR = "#d6604d"
INVALID_COLOR = "0.72"
EXACT_COLOR = "black"
APPROX_COLOR = "#1a9850"  # green: readable over red, blue and white, distinct from black


# --------------------------------------------------------------------------- helpers


def default_axes(dims: tuple[str, ...]) -> tuple[str, str | None]:
    """The plane a sweep is drawn in by default: λ vertical if swept, against the first
    other axis (the Note's λ × EA/m layout); otherwise the first two axes."""
    dims = tuple(dims)
    if len(dims) == 1:
        return dims[0], None
    if "lam" in dims:
        other = next(d for d in dims if d != "lam")
        return other, "lam"
    return dims[0], dims[1]


def format_value(value: float) -> str:
    """A number for a title: 2×10⁻⁹ style in mathtext for small or large values."""
    value = float(value)
    if value == 0 or 1e-3 <= abs(value) < 1e5:
        return f"{value:g}"
    exponent = math.floor(math.log10(abs(value)))
    mantissa = value / 10**exponent
    if abs(round(mantissa) - mantissa) < 1e-9:
        mantissa_text = f"{int(round(mantissa))}"
    else:
        mantissa_text = f"{mantissa:.3g}"
    if mantissa_text == "1":
        return rf"$10^{{{exponent}}}$"
    return rf"${mantissa_text}\times10^{{{exponent}}}$"


def _axis_label(ds: "xr.Dataset", dim: str) -> str:
    if dim in AXIS_LABELS:
        return AXIS_LABELS[dim]
    attrs = ds[dim].attrs
    name = attrs.get("long_name", dim)
    units = attrs.get("units")
    return f"{name} ({units})" if units and units != "1" else str(name)


UNITS_IN_LABELS = {"growth_rate": "1/s", "frequency": "rad/s"}
"""The units QUANTITY_LABELS spell out, which a dataset's own units attribute replaces."""


def _quantity_label(ds: "xr.Dataset", quantity: str) -> str:
    """The colour bar's label: the Note's wording, with the units the dataset declares
    (a model's growth rate is per its own time unit, "1/time", not 1/s)."""
    label = QUANTITY_LABELS.get(quantity, quantity)
    units = ds[quantity].attrs.get("units") if quantity in ds else None
    if units and quantity in UNITS_IN_LABELS and units != UNITS_IN_LABELS[quantity]:
        label = label.replace(f"({UNITS_IN_LABELS[quantity]})", f"({units})")
    return label


def _symbol(ds: "xr.Dataset", dim: str) -> str:
    if dim in SYMBOLS:
        return SYMBOLS[dim]
    return str(ds[dim].attrs.get("long_name", dim))


def _units(ds: "xr.Dataset", dim: str) -> str:
    if dim in UNITS:
        return UNITS[dim]
    return str(ds[dim].attrs.get("units", ""))


def _spacing(ds: "xr.Dataset", dim: str) -> str:
    spacing = ds[dim].attrs.get("spacing")
    return spacing if spacing in ("log", "linear") else infer_spacing(ds[dim].values)


def _edges(values: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around the grid points (geometric midpoints on a log axis)."""
    v = np.asarray(values, dtype=np.float64)
    t = np.log(v) if log else v
    if t.size == 1:
        half = 0.05 if log else (0.05 * abs(t[0]) or 0.5)
        e = np.array([t[0] - half, t[0] + half])
    else:
        mid = 0.5 * (t[1:] + t[:-1])
        e = np.concatenate([[2 * t[0] - mid[0]], mid, [2 * t[-1] - mid[-1]]])
    return np.exp(e) if log else e


def _panel_selection(
    ds: "xr.Dataset", x: str, y: str | None, slice: Mapping[str, float] | None, panels: int
) -> tuple[dict[str, Any], str | None, list[int]]:
    """Which values of the non-plotted axes are shown: ``(sliced, panel_dim, indices)``,
    ``sliced`` mapping sliced dims to the index of the nearest value."""
    plotted = {x} if y is None else {x, y}
    extra = [d for d in ds.valid.dims if d not in plotted]
    slice = dict(slice or {})
    for d in slice:
        if d not in ds.dims:
            raise ValueError(
                f"slice names {d!r}, which is not swept; swept axes are {', '.join(ds.valid.dims)}"
            )
        if d in plotted:
            raise ValueError(f"slice names {d!r}, which is an axis of the plot")
    sliced = {d: int(np.argmin(np.abs(ds[d].values - float(v)))) for d, v in slice.items()}
    rest = [d for d in extra if d not in sliced]
    if len(rest) > 1:
        raise ValueError(
            f"the plot shows {', '.join(sorted(plotted))} and one panel axis; give a slice for "
            f"all but one of {', '.join(rest)}"
        )
    if not rest:
        return sliced, None, [0]
    panel_dim = rest[0]
    n = ds.sizes[panel_dim]
    count = max(1, min(int(panels), MAX_PANELS, n))
    indices = sorted({int(round(i)) for i in np.linspace(0, n - 1, count)})
    return sliced, panel_dim, indices


def _norm_and_cmap(quantity: str, data: np.ndarray):
    from matplotlib import colors

    finite = data[np.isfinite(data)]
    if quantity == "growth_rate":
        vmax = float(np.max(np.abs(finite))) if finite.size else 1.0
        vmax = vmax if vmax > 0 else 1.0
        # Four decades each side of zero, then linear through it: near the boundary
        # the growth rate goes to zero, and its sign (red grows, blue decays) is what
        # the map must show; weak drag gives rates 1e3 times smaller than strong drag.
        linthresh = 10 ** (math.floor(math.log10(vmax)) - 4)
        norm = colors.SymLogNorm(linthresh=linthresh, vmin=-vmax, vmax=vmax, base=10)
        return norm, "RdBu_r"
    if quantity in ("stable", "valid"):
        cmap = colors.ListedColormap([UNSTABLE_COLOR, STABLE_COLOR])
        return colors.BoundaryNorm([-0.5, 0.5, 1.5], 2), cmap
    if finite.size and np.all(finite > 0) and finite.max() > 100 * finite.min():
        return colors.LogNorm(vmin=finite.min(), vmax=finite.max()), "viridis"
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    return colors.Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1.0), "viridis"


# --------------------------------------------------------------------------- maps


def plot_map(
    ds: "xr.Dataset",
    x: str | None = None,
    y: str | None = None,
    quantity: str = "growth_rate",
    *,
    slice: Mapping[str, float] | None = None,
    panels: int = MAX_PANELS,
    path: str | None = None,
    title: str | None = None,
    dpi: int = 130,
) -> "Figure":
    """Draw a sweep's ``quantity`` over the (x, y) plane, one panel per value of a third
    axis (at most ``panels`` ≤ 6, evenly chosen) or at the nearest values in ``slice``.

    - ``growth_rate`` on a symmetric-log diverging scale (red grows, blue decays);
      ``stable``/``valid`` in two colours; other quantities on a sequential scale.
    - The invalid region (no steady state) in grey, labelled.
    - In a plane with λ as one axis, the exact critical gradient λ*(other axis) (solid)
      and Eq. (21)'s (dashed); in other planes the exact stable/unstable contour and
      Eq. (21)'s contour λ = λ*_(21), at the plane's λ.
    - Axes in physical units, logarithmic where the axis is log-spaced.

    Args:
        ds: a Dataset from :func:`tetherjax.sweep`.
        x, y: dimensions on the horizontal and vertical axes (default: see
            :func:`default_axes`); ``y=None`` with a 1-D sweep draws a line plot.
        quantity: a data variable of ``ds``.
        slice: ``{dim: value}`` for dimensions not plotted (nearest value).
        panels: most panels for the remaining dimension.
        path: if given, the figure is saved there (PNG).
        title: figure title (default: from the Dataset's attributes).

    Returns:
        The :class:`matplotlib.figure.Figure`.

    Examples:
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> ds = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4), "ea_m": np.array([5.0, 20.0, 200.0])},
        ...               quantities=["stable", "growth_rate"], quiet=True)
        >>> fig = tj.plot_map(ds)                       # fig.savefig("map.png"), or path="map.png"
        >>> print(type(fig).__name__, [ax.get_xlabel() for ax in fig.axes][:1])
        Figure ['tether stiffness $EA/m$ (N/kg)']
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if quantity not in ds.data_vars:
        raise ValueError(
            f"quantity {quantity!r} is not in the Dataset; it has {', '.join(ds.data_vars)}"
        )
    dims = tuple(ds.valid.dims)
    if x is None and y is None:
        x, y = default_axes(dims)
    for name, d in (("x", x), ("y", y)):
        if d is not None and d not in dims:
            raise ValueError(
                f"plot {name} = {d!r} is not a swept axis; swept axes are {', '.join(dims)}"
            )
    if x is None or x == y:
        raise ValueError("plot x must be a swept axis, different from y")
    sliced, panel_dim, indices = _panel_selection(ds, x, y, slice, panels)
    base = ds.isel(sliced)

    ncols = min(3, len(indices))
    nrows = math.ceil(len(indices) / ncols)
    width = 4.6 * ncols + 1.6 if ncols > 1 else 7.4
    fig = Figure(figsize=(width, 3.9 * nrows + 1.6), layout="constrained")
    FigureCanvasAgg(fig)
    axs = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    for ax in axs.flat[len(indices):]:
        ax.set_visible(False)

    views = [base.isel({panel_dim: i}) if panel_dim else base for i in indices]

    def plane(view, var):
        data = view[var].broadcast_like(view.valid)
        return data.transpose(*((y, x) if y else (x,))).values

    stack = np.stack([plane(v, quantity).astype(np.float64) for v in views])
    norm, cmap = _norm_and_cmap(quantity, stack)
    handles: list[Any] = []
    any_invalid = False
    drawn: set[str] = set()
    mesh = None
    xlog = _spacing(ds, x) == "log"
    ylog = y is not None and _spacing(ds, y) == "log"

    for ax, view, values in zip(axs.flat, views, stack):
        valid = plane(view, "valid")
        any_invalid |= bool((~valid).any())
        if y is None:
            _line_panel(ax, view, x, quantity, values, valid, xlog)
        else:
            xe, ye = _edges(ds[x].values, xlog), _edges(ds[y].values, ylog)
            shown = np.ma.masked_where(~valid | ~np.isfinite(values), values)
            mesh = ax.pcolormesh(
                xe, ye, shown, norm=norm, cmap=cmap, shading="flat", gid="quantity"
            )
            if (~valid).any():
                grey = np.ma.masked_where(valid, np.ones_like(values))
                grey_map = _single(INVALID_COLOR)
                ax.pcolormesh(
                    xe, ye, grey, cmap=grey_map, vmin=0, vmax=2, shading="flat", gid="invalid"
                )
            drawn |= _boundaries(ax, view, x, y)
            ax.set_xlim(xe.min(), xe.max())
            ax.set_ylim(ye.min(), ye.max())
            ax.set_yscale("log" if ylog else "linear")
        ax.set_xscale("log" if xlog else "linear")
        if panel_dim:
            v = float(ds[panel_dim].values[indices[list(axs.flat).index(ax)]])
            ax.set_title(_value_text(ds, panel_dim, v), fontsize=10)
    for ax in axs[-1, :]:
        ax.set_xlabel(_axis_label(ds, x))
    for ax in axs[:, 0]:
        ax.set_ylabel(_axis_label(ds, y) if y else QUANTITY_LABELS.get(quantity, quantity))

    if y is not None:
        if quantity in ("stable", "valid"):
            labels = ("stable", "unstable") if quantity == "stable" else ("steady state", "none")
            handles += [
                Patch(color=STABLE_COLOR, label=labels[0]),
                Patch(color=UNSTABLE_COLOR, label=labels[1]),
            ]
        elif mesh is not None:
            bar = fig.colorbar(mesh, ax=axs, shrink=0.9, pad=0.02)
            label = _quantity_label(ds, quantity)
            if quantity == "growth_rate":
                label += "\nred: unstable (grows)   blue: stable (decays)"
            bar.set_label(label)
        if drawn & {"lambda_crit", "stable_contour", "growth_contour"}:
            label = (EXACT_LABEL if "lambda_crit" in drawn
                     else EXACT_CONTOUR_LABEL if "stable_contour" in drawn else GROWTH_CONTOUR_LABEL)
            handles.append(Line2D([], [], color=EXACT_COLOR, lw=2, label=label))
        if drawn & {"lambda_crit_approx", "approx_contour"}:
            handles.append(Line2D([], [], color=APPROX_COLOR, lw=1.8, ls="--", label=APPROX_LABEL))
    if any_invalid:
        handles.append(Patch(color=INVALID_COLOR, label=INVALID_LABEL))
    if handles:
        ncol = min(len(handles), 2 if ncols == 1 else 5)
        fig.legend(
            handles=handles, loc="outside lower center", ncol=ncol, fontsize=9, frameon=False
        )
    fig.suptitle(title or _default_title(ds, quantity, sliced, panel_dim), fontsize=11)
    if "valid" in ds and not bool(ds["valid"].any()):
        # Nothing to draw but the grey: say so in words, on every panel.
        for ax in fig.axes:
            if ax.get_label() != "<colorbar>":
                ax.text(0.5, 0.5, "no steady state anywhere in this sweep\n(every point is invalid)",
                        transform=ax.transAxes, ha="center", va="center", fontsize=10,
                        bbox={"facecolor": "white", "alpha": 0.8}, gid="no_steady_state")
    if path is not None:
        from .atomic import atomic_output

        if not isinstance(path, (str, os.PathLike)):  # a file object: written directly
            fig.savefig(path, dpi=dpi)
        else:
            with atomic_output(path) as tmp:
                fig.savefig(tmp, dpi=dpi)
    return fig


def _single(color: str):
    from matplotlib import colors

    return colors.ListedColormap([color, color])


def _boundaries(ax, view: "xr.Dataset", x: str, y: str) -> set[str]:
    """Exact and Eq. (21) boundaries in one panel; returns the gids drawn."""
    drawn: set[str] = set()
    if "lam" in (x, y) and "lambda_crit" in view:
        other = y if x == "lam" else x
        coord = view[other].values
        for var, style in (("lambda_crit", "-"), ("lambda_crit_approx", "--")):
            if var not in view or view[var].dims != (other,):
                continue
            crit = view[var].values
            xs, ys = (crit, coord) if x == "lam" else (coord, crit)
            color = EXACT_COLOR if var == "lambda_crit" else APPROX_COLOR
            ax.plot(xs, ys, color=color, lw=2 if style == "-" else 1.8, ls=style, gid=var)
            drawn.add(var)
        return drawn
    # Planes without λ: the contour of the exact classification, and Eq. (21)'s
    # boundary λ = λ*_(21) at this plane's λ.
    if view.sizes[x] < 2 or view.sizes[y] < 2:
        return drawn
    xs, ys = view[x].values, view[y].values
    lam = _plane_lambda(view)

    def level_contour(var: str, level: float, gid: str, only_valid: bool = False, **style) -> None:
        field = view[var].broadcast_like(view.valid).transpose(y, x).values.astype(np.float64)
        if only_valid:
            field[~view.valid.transpose(y, x).values] = np.nan
        finite = field[np.isfinite(field)]
        if finite.size and finite.min() < level < finite.max():
            ax.contour(xs, ys, field, levels=[level], **style).set_gid(gid)
            drawn.add(gid)

    # The exact boundary is where the plane's λ equals λ*: contouring the smooth λ*
    # field draws it without the staircase of a contour of the 0/1 classification.
    if "lambda_crit" in view and lam is not None:
        level_contour("lambda_crit", lam, "stable_contour", colors=EXACT_COLOR, linewidths=2)
    elif "growth_rate" in view:
        # Without λ* (a model's sweep, or a plane at one λ without it): the zero level
        # of the growth rate max Re s, which is continuous across the boundary, drawn
        # between grid points, instead of the staircase of the 0/1 classification.
        level_contour("growth_rate", 0.0, "growth_contour", only_valid=True, colors=EXACT_COLOR, linewidths=2)
    elif "stable" in view:
        stable = view.stable.transpose(y, x).values.astype(np.float64)
        stable[~view.valid.transpose(y, x).values] = np.nan
        if np.nanmin(stable, initial=1.0) < 0.5 < np.nanmax(stable, initial=0.0):
            lines = ax.contour(xs, ys, stable, levels=[0.5], colors=EXACT_COLOR, linewidths=2)
            lines.set_gid("stable_contour")
            drawn.add("stable_contour")
    if "lambda_crit_approx" in view and lam is not None:
        level_contour(
            "lambda_crit_approx", lam, "approx_contour", colors=APPROX_COLOR, linewidths=1.8, linestyles="--"
        )
    return drawn


def _plane_lambda(view: "xr.Dataset") -> float | None:
    if "lam" in view.coords and view["lam"].size == 1:
        return float(view["lam"].values)
    value = view.attrs.get("fixed_lam")
    return None if value is None else float(value)


def _line_panel(ax, view, x, quantity, values, valid, xlog) -> None:
    """A 1-D sweep: the quantity against the axis, invalid stretches shaded, λ* marked."""
    xs = view[x].values
    ax.plot(xs, np.where(valid, values, np.nan), color="k", lw=1.8, gid="quantity")
    if quantity == "growth_rate":
        ax.axhline(0.0, color="0.4", lw=0.8)
        finite = np.abs(np.asarray(values, dtype=float))[np.isfinite(values)]
        top = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
        ax.set_yscale("symlog", linthresh=10 ** (math.floor(math.log10(top)) - 3))
    if (~valid).any():
        edges = _edges(xs, xlog)
        for i in np.flatnonzero(~valid):
            ax.axvspan(edges[i], edges[i + 1], color=INVALID_COLOR, lw=0, gid="invalid")
    if x == "lam":
        for var, style in (("lambda_crit", "-"), ("lambda_crit_approx", "--")):
            if var in view and view[var].size == 1 and np.isfinite(view[var].values):
                color = EXACT_COLOR if var == "lambda_crit" else APPROX_COLOR
                ax.axvline(float(view[var].values), color=color, ls=style, lw=1.4, gid=var,
                           label=EXACT_LABEL if var == "lambda_crit" else APPROX_LABEL)
        ax.legend(fontsize=8, loc="best")


def _value_text(ds: "xr.Dataset", dim: str, value: float) -> str:
    """``ρ_s C_D S/m = 2×10⁻⁹ 1/m``."""
    return f"{_symbol(ds, dim)} = {format_value(value)} {_units(ds, dim)}"


def _default_title(
    ds: "xr.Dataset", quantity: str, sliced: Mapping[str, int], panel_dim: str | None
) -> str:
    """Two lines: the sweep and the quantity; the values held fixed."""
    name = ds.attrs.get("sweep_name")
    head = QUANTITY_LABELS.get(quantity, quantity).split(" (")[0]
    head = head[0].upper() + head[1:]
    if name:
        head = f"{name}: {head}"
    parts = []
    for field in ("lam", "ea_m", "rho_cds_m"):
        if f"fixed_{field}" in ds.attrs:
            parts.append(_value_text(ds, field, ds.attrs[f"fixed_{field}"]))
    for name, coord in ds.coords.items():  # planes the user selected, e.g. ds.sel(rho_cds_m=...)
        if coord.ndim == 0 and name not in ds.dims:
            parts.append(_value_text(ds, str(name), coord.values))
    for d, i in sliced.items():
        parts.append(_value_text(ds, d, ds[d].values[i]) + " (nearest)")
    main = ("lam", "ea_m", "rho_cds_m")
    others = [f for f in FIELDS if f not in main and f"fixed_{f}" in ds.attrs]
    if others and all(_is_paper(f, ds.attrs[f"fixed_{f}"]) for f in others):
        parts.append("other fields: the Note's values")
    else:
        parts += [_value_text(ds, f, ds.attrs[f"fixed_{f}"]) for f in others]
    return head + ("\n" + ", ".join(parts) if parts else "")


def _is_paper(field: str, value: float) -> bool:
    from .._model.params import PAPER

    return float(value) == PAPER[field]
