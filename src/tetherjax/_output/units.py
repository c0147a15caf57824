"""Units in printed summaries: every number with its unit, none for a dimensionless
one (no "1" printed as a unit)."""

from __future__ import annotations

from .._model.fields import with_unit as with_unit  # the one definition, below every stage

ATMOSPHERE_UNITS: dict[str, str] = {
    "preset": "", "f107": "sfu", "f107a": "sfu", "ap": "", "lat": "deg", "lon": "deg",
    "rho0": "kg/m³", "scale_height": "m", "h0": "m",
}
"""Units of the atmosphere inputs that sweeps and risk files may vary."""


def unit_of(name: str) -> str:
    """The SI unit of a field of ``tetherjax.Params``, an input of ``tetherjax.System``
    or an atmosphere input ("" where dimensionless or unknown)."""
    from .._model.params import UNITS
    from .._physics.system import INPUTS

    if name in UNITS:
        return UNITS[name]
    if name in INPUTS:
        return INPUTS[name][0]
    return ATMOSPHERE_UNITS.get(name, "")




def unit_ratio(num: str, den: str) -> str:
    """The unit of d(num)/d(den): ``"(N/kg)/(1/m)"``, ``"1/m"`` for a dimensionless
    numerator, ``"N/kg"`` for a dimensionless denominator, ``"1"`` for both."""
    num, den = (u if u not in ("", "1") else "1" for u in (num, den))
    if den == "1":
        return num
    return f"1/({den})" if num == "1" else f"({num})/({den})"
