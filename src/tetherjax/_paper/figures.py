"""The Note's Fig. 2: motion of the unstable mode in the (z, x) plane (matplotlib)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .reproduction import unstable_mode_locus
from .._model.params import Params


def plot_unstable_mode(path: str | Path, p: Params | None = None, periods: float = 10.0) -> Path:
    """Write a PNG of the unstable mode's locus in the (z, x) plane, as in Fig. 2 of
    the Note: the growing, slender ellipse traced by Re(v exp(s t)).

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Params.paper() if p is None else p
    t, z, x, s = unstable_mode_locus(p, periods=periods)
    fig, (ax, ax_t) = plt.subplots(1, 2, figsize=(11, 4.8), gridspec_kw={"width_ratios": [1.1, 1]})
    points = ax.scatter(z, x, c=t / 3600.0, s=1.5, cmap="viridis")
    ax.plot(z[:1], x[:1], "ko", ms=4, label="start (t = 0)")
    ax.set_xlabel("z, along-track displacement (normalised, +: along velocity)")
    ax.set_ylabel("x, radial displacement (normalised, +: up)")
    ax.set_title(f"Unstable mode, s = {s.real:.3g} ± {abs(s.imag):.3g}i 1/s")
    ax.set_aspect("equal", adjustable="datalim")
    ax.axhline(0, color="0.8", lw=0.6)
    ax.axvline(0, color="0.8", lw=0.6)
    ax.legend(loc="upper left", fontsize=8)
    fig.colorbar(points, ax=ax, label="time (h)")
    ax_t.plot(t / 3600.0, z, label="z(t)")
    ax_t.plot(t / 3600.0, x, label="x(t)")
    ax_t.plot(t / 3600.0, np.exp(s.real * t), "k--", lw=0.8, label=f"envelope exp({s.real:.3g} t)")
    ax_t.plot(t / 3600.0, -np.exp(s.real * t), "k--", lw=0.8)
    ax_t.set_xlabel("time (h)")
    ax_t.set_ylabel("displacement (normalised)")
    ax_t.set_title("Growth of the swinging")
    ax_t.legend(fontsize=8, loc="upper left")
    fig.suptitle(
        f"Fig. 2 reproduced: λ = {float(p.lam):.3g} 1/m, EA/m = {float(p.ea_m):g} N/kg, "
        f"ρ_s C_D S/m = {float(p.rho_cds_m):.3g} 1/m"
    )
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from .._output.atomic import atomic_output

    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    return path
