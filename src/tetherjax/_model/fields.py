"""The Note's seven parameters as a table: their names in order, SI units, meanings,
symbols and the values of the Note's numeric example.

Pure Python on purpose (it imports nothing): the command line's parser reads it before
JAX loads (``tetherjax_cli.parser``), so that an argument error answers at once.
``tetherjax._model.params`` re-exports every name."""

from __future__ import annotations

FIELDS: tuple[str, ...] = ("lam", "ea_m", "rho_cds_m", "radius", "omega", "omega_earth", "l0")
"""Names of the :class:`Params` fields, in order."""

UNITS: dict[str, str] = {
    "lam": "1/m",
    "ea_m": "N/kg",
    "rho_cds_m": "1/m",
    "radius": "m",
    "omega": "1/s",
    "omega_earth": "1/s",
    "l0": "m",
}
"""SI unit of each field."""

LONG_NAMES: dict[str, str] = {
    "lam": "density gradient λ = -d ln ρ / dh",
    "ea_m": "tether stiffness per subsatellite mass EA/m",
    "rho_cds_m": "drag parameter ρ_s C_D S / m",
    "radius": "orbit radius R of the main satellite",
    "omega": "orbital rate ω",
    "omega_earth": "Earth's (and the atmosphere's) rotation rate Ω",
    "l0": "unstretched tether length l0",
}
"""What each field means, for labels and messages."""

SYMBOLS: dict[str, str] = {
    "lam": "λ",
    "ea_m": "EA/m",
    "rho_cds_m": "ρ_s C_D S/m",
    "radius": "R",
    "omega": "ω",
    "omega_earth": "Ω",
    "l0": "l0",
}

PAPER: dict[str, float] = {
    "lam": 1.5e-4,
    "ea_m": 20.0,
    "rho_cds_m": 2e-9,
    "radius": 6.6e6,
    "omega": 1.18e-3,
    "omega_earth": 7e-5,
    "l0": 1e5,
}
"""The Note's numeric example (115 km, 500 kg, S = 10 m², C_D = 2.2, 1.2-mm tether)."""


def with_unit(value: str, unit: str) -> str:
    """``"12.3 N"``; a dimensionless value (unit "1" or none) without a unit."""
    return value if unit in ("", "1") else f"{value} {unit}"
