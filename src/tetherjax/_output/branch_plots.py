"""The figure of a branch of steady states (``tetherjax continue``): one state
component against the continued parameter, stable solid and unstable dashed, folds and
Hopf points marked, and the growth rate along the branch below."""

from __future__ import annotations

import os
from typing import Any

import numpy as np


def plot_branch(branch: Any, path: str | os.PathLike[str], state: str | None = None) -> None:
    """Write the figure of ``branch`` (an :class:`~tetherjax.EquilibriumBranch`) to
    ``path`` (PNG); ``state`` names the component drawn (default: the first)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(branch.state_names)
    k = names.index(state) if state is not None else 0
    mu, x = branch.parameter, branch.state[:, k]
    growth = branch.eigenvalues.real.max(axis=-1)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, constrained_layout=True,
                                      gridspec_kw={"height_ratios": [2, 1]})  # fmt: skip
    log = mu.min() > 0 and mu.max() / mu.min() > 100
    # Runs of equal stability, each drawn with its neighbour's end so the curve joins.
    change = np.flatnonzero(branch.stable[1:] != branch.stable[:-1]) + 1
    starts, ends = np.r_[0, change], np.r_[change, len(mu) - 1]
    for a, b in zip(starts, ends):
        stable = bool(branch.stable[a])
        seg = slice(a, b + 1)
        style = dict(color="tab:blue", ls="-", lw=1.8) if stable else dict(color="tab:red", ls="--", lw=1.4)
        top.plot(mu[seg], x[seg], **style)
        bottom.plot(mu[seg], growth[seg], **style)
    top.plot([], [], color="tab:blue", ls="-", label="stable")
    top.plot([], [], color="tab:red", ls="--", label="unstable")
    for points, marker, colour, label in ((branch.folds, "s", "k", "fold"), (branch.hopf_points, "o", "tab:orange", "Hopf")):
        if points:
            top.plot([p.parameter for p in points], [p.state[k] for p in points], marker, color=colour, ms=7,
                     label=f"{label} ({', '.join(f'{p.parameter:.6g}' for p in points)})")  # fmt: skip
    bottom.axhline(0.0, color="k", lw=0.6)
    if log:
        top.set_xscale("log")
    top.set_ylabel(f"{names[k]} at the steady state")
    bottom.set_ylabel("largest Re λ (1/time)")
    bottom.set_xlabel(f"{branch.name} ({branch.unit})")
    top.legend(fontsize=8)
    top.grid(True, alpha=0.3)
    bottom.grid(True, alpha=0.3)
    top.set_title(f"{branch.model}: steady states in {branch.name} ({len(mu)} points; {branch.stop})")
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
