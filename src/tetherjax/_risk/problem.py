"""The uncertain problem: which inputs are random, what is held fixed, and the
stability test that every sample goes through.

A sample of the uncertain inputs becomes a :class:`~tetherjax.Params` -- directly
(inputs are Params fields), or through the physical front end (inputs are System or
atmosphere fields; :func:`~tetherjax.operating_point` maps them to the Note's groups)
-- and is classified by the exact Routh–Hurwitz test of the core:

    unstable  ⇔  not is_stable(p),     margin = λ*/λ = lambda_crit(p) / p.lam.

``is_stable`` is False wherever no steady state exists (the tether cannot hold the
gravity-gradient load, or the drag is too strong, Eqs. (10)-(13)), so **samples without
a steady state count as unstable**: a design that has no equilibrium has failed, and
counting it as stable would under-state the risk.  They are counted separately too
(``Risk.no_steady_state``), and their margin is NaN.  Wherever a steady state exists,
unstable ⇔ λ > λ* (the stable λ-interval of the core's λ-form starts at 0 for every
trailing subsatellite), i.e. margin < 1.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._model.params import _RANGES, FIELDS, PAPER, UNITS, Params, _range_text
from .._numerics.fusion import materialised
from .._stability.routh_hurwitz import interval_from_form, lambda_form, stable_in_lambda
from .distributions import Inputs, RiskInputError, as_distribution, cholesky_of_correlation


@jax.tree_util.register_pytree_node_class
class Problem:
    """Uncertain inputs, fixed values, and (physical path) the System and atmosphere.

    Params path (``system`` None): input and fixed names are Params fields; fields
    neither random nor fixed take the Note's values (:data:`~tetherjax._model.params.PAPER`).
    Physical path: input and fixed names are stored System fields (cd, mass, area, ea,
    l0, radius, ...), ``altitude`` (main satellite, m), the hardware inputs
    (:data:`HARDWARE_INPUTS`: Young's modulus, tether diameter, body area, drag length)
    or fields of the atmosphere (f107, f107a, ap for NRLMSIS; f107 for an NRLMSIS table
    over F10.7 levels; rho0, scale_height, h0 for the exponential model).
    """

    def __init__(self, inputs: Inputs, fixed: Mapping[str, Any], system=None, atmosphere=None,
                 scale: Mapping[str, Any] | None = None):
        self.inputs = inputs
        self.fixed = dict(fixed)
        self.system = system
        self.atmosphere = atmosphere
        self.scale = dict(scale or {})

    def tree_flatten(self):
        keys = tuple(sorted(self.fixed))
        skeys = tuple(sorted(self.scale))
        return (self.inputs, tuple(self.fixed[k] for k in keys), self.system,
                self.atmosphere, tuple(self.scale[k] for k in skeys)), (keys, skeys)

    @classmethod
    def tree_unflatten(cls, aux, children):
        keys, skeys = aux
        inputs, values, system, atmosphere, scales = children
        return cls(inputs, dict(zip(keys, values)), system, atmosphere,
                   dict(zip(skeys, scales)))

    @property
    def physical(self) -> bool:
        return self.system is not None

    @property
    def traceable(self) -> bool:
        return not self.physical or bool(self.atmosphere.traceable)

    def with_values(self, theta: Mapping[str, Any]) -> "Problem":
        """A copy with design values replaced: ``name`` (a fixed value, or a field
        taking its default), ``input.parameter`` (a distribution's parameter), or an
        uncertain input's own name: its median becomes the value and its spread scales
        with it (the samples are multiplied by value / median: relative tolerances such
        as EA ± 10 % are kept)."""
        fixed = dict(self.fixed)
        scale = dict(self.scale)
        dists = list(self.inputs.dists)
        for name, value in theta.items():
            if "." in name:
                field, param = name.split(".", 1)
                i = self.inputs.names.index(field)
                dists[i] = dists[i].replace(**{param: value})
            elif name in self.inputs.names:
                scale[name] = value / median(self.inputs.dists[self.inputs.names.index(name)])
            else:
                fixed[name] = value
        inputs = Inputs(self.inputs.names, dists, self.inputs.chol)
        return Problem(inputs, fixed, self.system, self.atmosphere, scale)

    def samples(self, eps: jax.Array) -> dict[str, jax.Array]:
        """The uncertain inputs at independent standard normals ``eps`` (..., dim),
        with the design scales applied."""
        x = self.inputs.transform(eps)
        return {k: v * self.scale[k] if k in self.scale else v for k, v in x.items()}

    def params(self, x: Mapping[str, jax.Array]) -> Params:
        """The Note's groups for samples ``x`` (traceable path; see :func:`params_host`)."""
        if not self.physical:
            values = {**PAPER, **self.fixed, **x}
            return Params(**{f: jnp.asarray(values[f], dtype=jnp.float64) for f in FIELDS})
        from .._physics.operating_point import operating_point

        system, atmosphere = self.physical_inputs(x)
        return operating_point(system, atmosphere).params

    def physical_inputs(self, x: Mapping[str, Any]):
        """The System and atmosphere of samples ``x`` (with the fixed values): System
        fields replaced, ``altitude`` into the radius, the hardware inputs into the
        stored fields they determine (EA = E π d²/4, S = body_area + d × drag_length,
        by the System's own formulas; NaN, hence a failed sample, where E or d is not
        positive or body_area or drag_length negative)."""
        from .._physics.system import drag_area, tether_stiffness

        values = {**self.fixed, **x}
        hw = {k: jnp.asarray(values.pop(k), jnp.float64) for k in HARDWARE_INPUTS
              if k in values}
        if "youngs_modulus" in hw:
            e, d = hw["youngs_modulus"], hw["tether_diameter"]
            values["ea"] = jnp.where((e > 0) & (d > 0), tether_stiffness(e, d), jnp.nan)
        if "drag_length" in hw:
            body, d, length = hw["body_area"], hw["tether_diameter"], hw["drag_length"]
            values["area"] = jnp.where((body >= 0) & (d > 0) & (length >= 0),
                                       drag_area(body, d, length), jnp.nan)
        atm_names = atmosphere_fields(self.atmosphere)
        sys_changes = {k: v for k, v in values.items() if k not in atm_names}
        atm_changes = {k: v for k, v in values.items() if k in atm_names}
        if "altitude" in sys_changes:
            sys_changes["radius"] = self.system.earth_radius + sys_changes.pop("altitude")
        system = self.system.replace(**sys_changes)
        atmosphere = dataclasses.replace(self.atmosphere, **atm_changes) if atm_changes \
            else self.atmosphere
        return system, atmosphere


HARDWARE_INPUTS = ("youngs_modulus", "tether_diameter", "body_area", "drag_length")
"""System inputs that are not stored fields but determine them (physical path):
EA = E π d²/4 from ``youngs_modulus`` and ``tether_diameter``; the drag area
S = ``body_area`` + ``tether_diameter`` × ``drag_length``."""


def atmosphere_fields(atmosphere) -> tuple[str, ...]:
    """The numeric fields of an atmosphere pytree that may be uncertain: for the
    NRLMSIS table only ``f107`` (its F10.7 level, with the 81-day mean equal to it),
    and only in a table over several levels."""
    from .._physics.table import TabulatedAtmosphere

    if atmosphere is None:
        return ()
    if isinstance(atmosphere, TabulatedAtmosphere):
        return ("f107",) if np.shape(atmosphere.levels)[0] > 1 else ()
    # The atmospheres' pytree children are their first dataclass fields, in order.
    names = tuple(f.name for f in dataclasses.fields(atmosphere))
    return names[: len(atmosphere.tree_flatten()[0])]


class Verdict(NamedTuple):
    """Per-sample stability: ``unstable`` (bool), ``log_margin`` = ln(λ*/λ) (NaN
    without a steady state) and ``steady`` (a steady state exists)."""

    unstable: jax.Array
    log_margin: jax.Array
    steady: jax.Array


def verdict(p: Params) -> Verdict:
    """The exact stability test of every sample (see the module docstring): the core's
    λ-form is computed once and gives both the Routh–Hurwitz verdict and λ*."""
    form = lambda_form(p)
    lam = jnp.broadcast_to(jnp.asarray(p.lam, jnp.float64), p.shape)
    stable = jnp.broadcast_to(stable_in_lambda(form, lam), p.shape)
    # λ* from the same form (stability_interval would build it a second time).
    _, lam_star, interval_ok = interval_from_form(form)
    lam_star = jnp.broadcast_to(lam_star, p.shape)
    steady = jnp.broadcast_to(form.valid, p.shape) & jnp.isfinite(lam)
    ok = jnp.broadcast_to(interval_ok, p.shape) & jnp.isfinite(lam_star) & (lam > 0)
    # The three results packed into one array, written once: each separate output
    # would be an XLA fusion recomputing the whole form (tetherjax._numerics.fusion).
    code = stable.astype(jnp.float64) + 2.0 * steady.astype(jnp.float64)
    # The mark of "no λ*" is finite (-1; λ* > 0 where ok): a NaN real part would make
    # the imaginary part NaN too in XLA's complex division (fusion.materialised) and
    # lose the verdict.
    packed = materialised(jax.lax.complex(jnp.where(ok, lam_star, -1.0), code))
    lam_star, code = jnp.real(packed), jnp.imag(packed)
    stable, steady, ok = (code == 1.0) | (code == 3.0), code >= 2.0, lam_star > 0
    # Double where: masked points give NaN without NaN in the derivatives of the rest.
    # The ratio itself may overflow (λ* ~ 1e300 for the stiffest tethers, λ ~ 1e-300);
    # then the difference of the logarithms.
    num, den = jnp.where(ok, lam_star, 1.0), jnp.where(ok, lam, 1.0)
    ratio = num / den
    in_range = jnp.isfinite(ratio) & (ratio > 0)
    log_margin = jnp.where(in_range, jnp.log(jnp.where(in_range, ratio, 1.0)),
                           jnp.log(num) - jnp.log(den))
    log_margin = jnp.where(ok, log_margin, jnp.nan)
    return Verdict(~stable, log_margin, steady)


def _check_fixed_params(fixed: Mapping[str, Any]) -> dict[str, float]:
    out = {}
    for name, value in fixed.items():
        if name not in FIELDS:
            raise RiskInputError(f"unknown field {name!r} in fixed; Params fields are "
                                 f"{', '.join(FIELDS)}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise RiskInputError(f"fixed {name} = {value!r} is not a number") from None
        lo, hi, inclusive = _RANGES[name]
        if not (math.isfinite(v) and (v >= lo if inclusive else v > lo) and v < hi):
            raise RiskInputError(f"fixed {name} = {v!r} {UNITS[name]} is outside the allowed "
                                 f"range {_range_text(name)} {UNITS[name]}")
        out[name] = v
    return out


def physical_names(system, atmosphere) -> tuple[str, ...]:
    from .._physics.system import SYSTEM_FIELDS

    return tuple(f for f in SYSTEM_FIELDS if f != "omega") + ("altitude",) + \
        HARDWARE_INPUTS + atmosphere_fields(atmosphere)


def _check_hardware(given: set[str]) -> None:
    """The hardware inputs come in the System's combinations (uncertain or fixed)."""
    def need(name, partners, why):
        missing = [p for p in partners if p not in given]
        if name in given and missing:
            raise RiskInputError(f"{name} needs {' and '.join(missing)} (fixed or uncertain): "
                                 f"{why}")

    def clash(one, other):
        if one in given and other in given:
            raise RiskInputError(f"give {one} or {other}, not both: {one} is determined by "
                                 f"{other} and its partners")

    need("youngs_modulus", ("tether_diameter",), "EA = E π d²/4")
    need("drag_length", ("tether_diameter", "body_area"), "S = body_area + d × drag_length")
    need("body_area", ("tether_diameter", "drag_length"), "S = body_area + d × drag_length")
    if "tether_diameter" in given and "youngs_modulus" not in given \
            and "drag_length" not in given:
        raise RiskInputError("tether_diameter enters EA = E π d²/4 (give youngs_modulus) "
                             "and the drag area S = body_area + d × drag_length (give "
                             "body_area and drag_length); give at least one pair")
    if "tether_diameter" in given and "drag_length" not in given and "area" not in given:
        raise RiskInputError("tether_diameter also sets the tether's drag area: give "
                             "body_area and drag_length (S = body_area + d × drag_length), "
                             "or a fixed area (m²) to hold S as it is")
    clash("ea", "youngs_modulus")
    clash("area", "drag_length")


def _check_table_inputs(atmosphere, distributions, fixed) -> None:
    """F10.7 on an NRLMSIS table must stay inside its levels: a fixed value, and an
    uncertain one at its quantiles of ±6 standard normals (2e-9 of the samples beyond:
    those fail, as every sample with an atmosphere input outside the model does)."""
    from .._physics.table import TabulatedAtmosphere

    if not isinstance(atmosphere, TabulatedAtmosphere):
        return
    levels = np.asarray(atmosphere.levels, dtype=np.float64)
    if levels.size < 2:
        for name in ("f107", "f107a", "ap"):
            if name in distributions or name in fixed:
                raise RiskInputError(
                    f"{name!r}: this NRLMSIS table has a single F10.7 level "
                    f"({levels[0]:g} sfu); tabulate(f107=levels) makes f107 an input "
                    "(with f107a equal to it; Ap stays the table's)")
        return
    for name in ("f107a", "ap"):
        if name in distributions or name in fixed:
            raise RiskInputError(
                f"{name!r} is not an input of an NRLMSIS table: its F10.7 levels set f107 "
                "and f107a together and hold Ap; use the host MSISAtmosphere for "
                f"{name}, or one table per value")
    lo, hi = float(levels[0]), float(levels[-1])
    if "f107" in fixed and not lo <= float(fixed["f107"]) <= hi:
        raise RiskInputError(f"fixed f107 = {fixed['f107']!r} sfu is outside the table's "
                             f"F10.7 levels [{lo:g}, {hi:g}] sfu")
    if "f107" in distributions:
        dist = as_distribution("f107", distributions["f107"])
        ends = np.asarray(dist.from_normal(jnp.asarray([-6.0, 6.0])), dtype=np.float64)
        if not (lo <= ends.min() and ends.max() <= hi):
            raise RiskInputError(
                f"f107: {dist.describe()} reaches [{ends.min():.6g}, {ends.max():.6g}] "
                f"sfu (±6 standard deviations), outside the table's F10.7 levels "
                f"[{lo:g}, {hi:g}] sfu; tabulate over wider levels")


def make_problem(distributions: Mapping[str, Any], fixed: Mapping[str, Any] | None = None,
                 correlation: Any = None, system=None, atmosphere=None) -> Problem:
    """Check and assemble a :class:`Problem` (see :func:`~tetherjax.risk`)."""
    if not isinstance(distributions, Mapping) or len(distributions) == 0:
        raise RiskInputError("give at least one uncertain input: a dict "
                             "{field: distribution}")
    fixed = dict(fixed or {})
    names = tuple(distributions)
    if (system is None) != (atmosphere is None):
        raise RiskInputError("give system and atmosphere together (or neither)")
    if system is None:
        allowed = FIELDS
        fixed = _check_fixed_params(fixed)
    else:
        _check_table_inputs(atmosphere, distributions, fixed)
        allowed = physical_names(system, atmosphere)
        for name, value in fixed.items():
            if name not in allowed:
                raise RiskInputError(f"unknown input {name!r} in fixed; allowed: "
                                     f"{', '.join(allowed)}")
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise RiskInputError(f"fixed {name} = {value!r} is not a finite number")
        if system.shape != () or atmosphere.shape != ():
            raise RiskInputError("system and atmosphere must be scalar (one design); "
                                 "make the uncertain inputs distributions instead")
        _check_hardware(set(fixed) | set(names))
    for name in names:
        if name not in allowed:
            raise RiskInputError(f"unknown uncertain input {name!r}; allowed: "
                                 f"{', '.join(allowed)}")
        if name in fixed:
            raise RiskInputError(f"{name!r} is both uncertain and fixed")
    if "altitude" in names and "radius" in names:
        raise RiskInputError("give the orbit's uncertainty as altitude or radius, not both")
    dists = tuple(as_distribution(n, distributions[n]) for n in names)
    chol = cholesky_of_correlation(correlation, names)
    return Problem(Inputs(names, dists, jnp.asarray(chol)), fixed, system, atmosphere)


def median(dist) -> jax.Array:
    """The median of a distribution: its sample at the normal variate 0 (traceable)."""
    return dist.from_normal(jnp.zeros((), jnp.float64))


def nominal_fixed_value(problem: Problem, name: str) -> float:
    """The current value of a design input ``name`` (fixed, else its default; an
    uncertain input's median)."""
    if name in problem.inputs.names:
        return float(median(problem.inputs.dists[problem.inputs.names.index(name)])) * \
            float(problem.scale.get(name, 1.0))
    if "." in name:
        field, param = name.split(".", 1)
        return float(getattr(problem.inputs.dists[problem.inputs.names.index(field)], param))
    if name in problem.fixed:
        return float(problem.fixed[name])
    if not problem.physical:
        return float(PAPER[name])
    if name == "altitude":
        return float(problem.system.altitude)
    if name in atmosphere_fields(problem.atmosphere):
        return float(getattr(problem.atmosphere, name))
    return float(np.asarray(getattr(problem.system, name)))


def check_design_name(problem: Problem, name: str) -> None:
    """A design input must be a field (fixed, defaulted, or uncertain: then its median
    is designed with the spread scaling along), or a distribution parameter
    ``input.parameter`` of a continuous distribution."""
    if "." in name:
        field, param = name.split(".", 1)
        if field not in problem.inputs.names:
            raise RiskInputError(f"design input {name!r}: {field!r} is not an uncertain "
                                 f"input ({', '.join(problem.inputs.names)})")
        dist = problem.inputs.dists[problem.inputs.names.index(field)]
        if not dist.continuous or param not in dist.parameters:
            raise RiskInputError(f"design input {name!r}: {type(dist).__name__} has no "
                                 f"differentiable parameter {param!r}")
        return
    allowed = FIELDS if not problem.physical else physical_names(problem.system,
                                                                 problem.atmosphere)
    if name not in allowed:
        raise RiskInputError(f"design input {name!r} must be a field (one of "
                             f"{', '.join(allowed)}) or input.parameter")
    if name in HARDWARE_INPUTS and name not in problem.fixed \
            and name not in problem.inputs.names:
        raise RiskInputError(f"design input {name!r} must be a fixed or uncertain input "
                             "of the problem (with its partners: youngs_modulus with "
                             "tether_diameter, body_area and drag_length with it)")
