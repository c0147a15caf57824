"""Reproduction of the Note's numeric example: steady state, Eq. (21), Table 1.

Each printed number of the Note is set beside what the equations give, compared within
the digits it was printed with.  Where they disagree the equations win, and the reason
is recorded with the row.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._equilibrium.steady_state import equilibrium
from .._model.params import Params
from .._spectrum.quartic import eigenmodes, note_mode_shape
from .._stability.routh_hurwitz import lambda_crit, lambda_crit_approx

SUBSATELLITE_MASS = 500.0
"""kg, the Note's hardware; only T_s needs it (every other quantity is per unit mass)."""

TABLE1_CASES = ((2e-9, 1.5e-4), (2e-9, 0.2e-4), (4e-9, 1.5e-4))
"""(ρ_s C_D S/m, λ) of the three cases of Table 1."""

# Table 1 as printed: per case, per mode (fast, slow): eigenvalue (re, im), x, z (re, im)
# for the root of positive imaginary part.  Three significant digits throughout.
TABLE1_PRINTED = {
    (2e-9, 1.5e-4): (((-5.25e-5, 1.42e-2), 9.82e-1, (8.37e-2, 1.69e-1)),
                     ((4.15e-5, 2.23e-3), 1.32e-1, (-9.69e-1, -2.11e-1))),
    (2e-9, 0.2e-4): (((-1.03e-5, 1.42e-2), 9.79e-1, (1.18e-1, 1.69e-1)),
                     ((-6.42e-7, 2.03e-3), 1.31e-1, (-9.73e-1, -1.91e-1))),
    (4e-9, 1.5e-4): (((-1.08e-4, 1.41e-2), 9.70e-1, (1.70e-1, 1.75e-1)),
                     ((8.61e-5, 2.78e-3), 2.63e-1, (-9.55e-1, -1.35e-1))),
}

STEADY_PRINTED = {"X_s": (-1.01e5, 3), "Z_s": (-1.28e4, 3), "T_s": (4.27e2, 3), "l_s": (1.021e5, 4)}
RHS21_PRINTED = (2.25e-5, 3)

DISCREPANCIES = {
    "T_s": (
        "Eq. (10) gives T_s = 3 m ω² l_s = 213 N for the Note's m = 500 kg (T_s/m = 0.4266 "
        "N/kg; Eq. (12) agrees: EA (l_s - l0)/l0 = 1e4 N x 0.02133); the printed 427 N is "
        "twice that, T_s/m times 1000 kg, a slip in the print"
    ),
}


class Row(NamedTuple):
    """One printed number beside the computed one."""

    quantity: str
    computed: float
    printed: float
    digits: int
    reproduced: bool
    note: str

    @property
    def rel_diff(self) -> float:
        return (self.computed - self.printed) / abs(self.printed)


def agrees_to_print(computed: float, printed: float, digits: int) -> bool:
    """True when ``computed`` rounds to ``printed`` at ``digits`` significant digits,
    i.e. lies within half a unit of the printed last digit."""
    if printed == 0:
        return abs(computed) < 0.5 * 10.0 ** (-digits)
    exponent = math.floor(math.log10(abs(printed)))
    half_unit = 0.5 * 10.0 ** (exponent - digits + 1)
    return abs(computed - printed) <= half_unit * (1 + 1e-9)


def _row(quantity: str, computed: float, printed: float, digits: int, key: str = "") -> Row:
    ok = agrees_to_print(computed, printed, digits)
    note = "" if ok else DISCREPANCIES.get(key or quantity, "not reproduced; no reason known")
    return Row(quantity, float(computed), printed, digits, bool(ok), note)


def steady_state_rows(p: Params | None = None) -> list[Row]:
    """Steady state and Eq. (21) of the numeric example against the print."""
    p = Params.paper() if p is None else p
    eq = equilibrium(p)
    computed = {
        "X_s": float(eq.X),
        "Z_s": float(eq.Z),
        "T_s": float(eq.tension_m) * SUBSATELLITE_MASS,
        "l_s": float(eq.l),
    }
    rows = [_row(name, computed[name], *STEADY_PRINTED[name]) for name in STEADY_PRINTED]
    rows.append(_row("rhs of Eq. (21)", float(lambda_crit_approx(p)), *RHS21_PRINTED))
    return rows


def table1_rows() -> list[Row]:
    """Every entry of Table 1 (eigenvalues, and x, z eigenvector components normalised
    as the Note does: |x|² + |z|² = 1, x real) against the print."""
    rows = []
    for rho, lam in TABLE1_CASES:
        p = Params.paper(rho_cds_m=rho, lam=lam)
        vals, vecs = eigenmodes(p)
        xs, zs = note_mode_shape(vecs)
        vals, xs, zs = np.asarray(vals), np.asarray(xs), np.asarray(zs)
        for mode, (name, col) in enumerate((("fast", 0), ("slow", 2))):
            (ev_re, ev_im), x_pr, (z_re, z_im) = TABLE1_PRINTED[(rho, lam)][mode]
            tag = f"ρCDS/m={rho:.0e} λ={lam:.1e} {name}"
            rows += [
                _row(f"{tag} Re s", vals[col].real, ev_re, 3),
                _row(f"{tag} Im s", vals[col].imag, ev_im, 3),
                _row(f"{tag} x", xs[col], x_pr, 3),
                _row(f"{tag} Re z", zs[col].real, z_re, 3),
                _row(f"{tag} Im z", zs[col].imag, z_im, 3),
            ]
    return rows


def summary_values(p: Params | None = None) -> dict[str, float]:
    """λ* exact beside Eq. (21) for the numeric example."""
    p = Params.paper() if p is None else p
    exact = float(lambda_crit(p))
    approx = float(lambda_crit_approx(p))
    return {"lambda_crit": exact, "lambda_crit_approx": approx, "rel_diff": (approx - exact) / exact}


def unstable_mode_locus(p: Params | None = None, periods: float = 10.0, samples: int = 2000):
    """The unstable mode's motion (z(t), x(t)) from its eigenvector, as in Fig. 2:
    Re(v exp(s t)) over ``periods`` periods of the mode, v normalised as in Table 1.

    Returns:
        ``(t, z, x, s)``: times (s), z and x (arbitrary units), and the eigenvalue.
    """
    p = Params.paper() if p is None else p
    vals, vecs = eigenmodes(p)
    xs, zs = note_mode_shape(vecs)
    vals, xs, zs = np.asarray(vals), np.asarray(xs), np.asarray(zs)
    j = int(np.argmax(vals.real))
    s = vals[j]
    t = np.linspace(0.0, periods * 2 * np.pi / abs(s.imag), samples)
    phasor = np.exp(s * t)
    return t, (zs[j] * phasor).real, (xs[j] * phasor).real, s
