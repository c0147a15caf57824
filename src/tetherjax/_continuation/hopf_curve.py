"""Continuation of a curve of Hopf points in two parameters, with its Bautin points
(l1 = 0): ``model.continue_hopf(p, mu, nu, nu_lo, nu_hi, mu_lo=, mu_hi=)``.

The curve {(x, μ, ν) : f(x, μ, ν) = 0, Δ_{n-1}(x, μ, ν) = 0} is followed by the same
pseudo-arclength continuation as a branch of steady states
(:mod:`tetherjax._continuation.equilibria`), on n + 1 equations in n + 2 unknowns: the
steady state's and the Hopf test function Δ_{n-1}, the (n−1)-th Hurwitz determinant of
the Jacobian's scaled characteristic polynomial (the engine's own,
:mod:`tetherjax._stability.hurwitz`; a standard extended system in the sense of
Kuznetsov, *Elements of Applied Bifurcation Theory*, Sec. 10.2.2, with the
Hurwitz determinant in place of the bialternate product: both vanish where two
eigenvalues sum to zero).  Every point carries the frequency ω (the complex pair on the
axis) and the first Lyapunov coefficient l1 (:func:`tetherjax.hopf_coefficients` on the
curve's own state); **Bautin points** (generalised Hopf, l1 = 0: the onset changes
from sub- to supercritical) are located where l1 changes sign, by the secant-bisection
on the arclength, each trial corrected onto the curve.

Δ_{n-1} also vanishes at a neutral saddle (two real eigenvalues ±κ): the curve stops
there ("neutral saddle"), as it does where it leaves the parameters' ranges.  The
characteristic polynomial serves up to 12 states
(:data:`~tetherjax._spectrum.polynomial.POLYNOMIAL_N`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from .._model.parameters import ModelParams
from .equilibria import MAX_TURN, _corrected, _corrector, _critical_pair, _l1, _locate, _scales, _state_jacobian, _tangent

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model


@dataclasses.dataclass(frozen=True)
class BautinPoint:
    """A generalised Hopf point (l1 = 0) on a Hopf curve.

    Attributes:
        mu, nu: the two parameters there (their units).
        state: the steady state there (n,).
        omega: the Hopf frequency (1/time).

    Examples:
        >>> import tetherjax as tj
        >>> [f.name for f in __import__("dataclasses").fields(tj.BautinPoint)]
        ['mu', 'nu', 'state', 'omega']
    """

    mu: float
    nu: float
    state: np.ndarray
    omega: float


@dataclasses.dataclass(frozen=True)
class HopfCurve:
    """A curve of Hopf points of a model in two parameters.

    Attributes:
        model: the model's name.
        names: the two parameters (mu, nu).
        units: their units.
        mu, nu: (m,) the curve, in the order followed.
        state: (m, n) the steady state along it.
        omega: (m,) the Hopf frequency (1/time).
        l1: (m,) the first Lyapunov coefficient (1/state²; < 0 supercritical).
        arclength: (m,) scaled arclength from the start.
        bautin: the Bautin points found (:class:`BautinPoint`).
        stop: ``"left the ranges"``, ``"neutral saddle"``, ``"max_steps"`` or
            ``"step too small"``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):     # Bautin normal form: Re λ = mu, l1 ∝ nu (a Bautin point at mu = nu = 0)
        ...     r2 = x[0] ** 2 + x[1] ** 2
        ...     a = p["mu"] + p["nu"] * r2 - r2 * r2
        ...     return jnp.array([a * x[0] - x[1], x[0] + a * x[1]])
        ...
        >>> m = tj.Model("bautin", field, {"mu": 0.0, "nu": -1.0}, equilibrium=lambda p: jnp.zeros(2))
        >>> c = m.continue_hopf(m.params(), "mu", "nu", -1.0, 1.0, mu_lo=-1.0, mu_hi=1.0)
        >>> print(f"Bautin at nu = {abs(c.bautin[0].nu):.1e}; l1 = 2 nu: {c.l1[0]:+.2f} at nu = {c.nu[0]:+.2f}")
        Bautin at nu = 0.0e+00; l1 = 2 nu: -2.00 at nu = -1.00
    """

    model: str
    names: tuple[str, str]
    units: tuple[str, str]
    mu: np.ndarray
    nu: np.ndarray
    state: np.ndarray
    omega: np.ndarray
    l1: np.ndarray
    arclength: np.ndarray
    bautin: tuple[BautinPoint, ...]
    stop: str

    def to_dataset(self):
        """The curve as an ``xarray.Dataset`` (dimensions ``point``, ``state`` and
        ``bautin``)."""
        import xarray as xr

        a, b = self.names
        n = self.state.shape[1]
        return xr.Dataset(
            {
                a: (("point",), self.mu, {"units": self.units[0]}),
                b: (("point",), self.nu, {"units": self.units[1]}),
                "steady_state": (("point", "state"), self.state),
                "omega": (("point",), self.omega, {"units": "1/time"}),
                "l1": (("point",), self.l1, {"long_name": "first Lyapunov coefficient (< 0: supercritical)"}),
                "arclength": (("point",), self.arclength),
                f"bautin_{a}": (("bautin",), np.array([p.mu for p in self.bautin], dtype=float)),
                f"bautin_{b}": (("bautin",), np.array([p.nu for p in self.bautin], dtype=float)),
                "bautin_state": (("bautin", "state"), np.array([p.state for p in self.bautin], dtype=float).reshape(-1, n)),
            },
            attrs={"model": self.model, "stop": self.stop, "method": "tetherjax._continuation.hopf_curve"},
        )


def continue_hopf(
    model: Model,
    p: ModelParams,
    mu: str,
    nu: str,
    nu_lo: float,
    nu_hi: float,
    *,
    mu_lo: float,
    mu_hi: float,
    step: float = 0.005,
    max_step: float = 0.05,
    max_steps: int = 2000,
) -> HopfCurve:
    """Follow the Hopf points of ``model`` in (``mu``, ``nu``) from the Hopf point in
    ``mu`` ∈ [mu_lo, mu_hi] at ``nu = nu_lo`` while both stay in their ranges (module
    docstring).

    Args:
        model: a :class:`~tetherjax.Model` of at most 12 states.
        p: its other parameters (scalars; None for the defaults).
        mu, nu: the two parameters.
        nu_lo, nu_hi: ``nu``'s range; the curve starts at ``nu_lo``, heading up.
        mu_lo, mu_hi: ``mu``'s range, where the start is solved
            (:meth:`~tetherjax.Model.find_boundary`: one Hopf crossing there).
        step, max_step, max_steps: as for :func:`~tetherjax.continue_equilibria`.

    Returns:
        :class:`HopfCurve`.

    Raises:
        ValueError: bad names or ranges, more than 12 states, or no Hopf point in
            [mu_lo, mu_hi] at ``nu_lo``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):     # Hopf points where mu = nu**2 (Re λ = mu - nu**2), l1 = -2
        ...     r2 = x[0] ** 2 + x[1] ** 2
        ...     a = p["mu"] - p["nu"] ** 2 - r2
        ...     return jnp.array([a * x[0] - x[1], x[0] + a * x[1]])
        ...
        >>> m = tj.Model("parabola", field, {"mu": 0.0, "nu": 0.0}, equilibrium=lambda p: jnp.zeros(2))
        >>> c = tj.continue_hopf(m, None, "mu", "nu", -1.0, 1.0, mu_lo=-0.5, mu_hi=2.0)
        >>> print(bool(abs(c.mu - c.nu ** 2).max() < 1e-12), f"{c.l1.min():.3f} {c.l1.max():.3f}", c.bautin)
        True -2.000 -2.000 ()
    """
    from .._boundary.model_search import BoundaryKind
    from .._spectrum.polynomial import POLYNOMIAL_N

    p = model.params() if p is None else p
    for name in (mu, nu):
        if name not in model.names:
            raise ValueError(f"{name!r} is not a parameter of {model.name!r}; parameters are {', '.join(model.names)}")
    if mu == nu:
        raise ValueError("mu and nu must be two different parameters")
    if model.n_states > POLYNOMIAL_N:
        raise ValueError(f"continue_hopf uses the characteristic polynomial: at most {POLYNOMIAL_N} states, "
                         f"{model.name!r} has {model.n_states}")  # fmt: skip
    ranges = {"mu": (float(mu_lo), float(mu_hi)), "nu": (float(nu_lo), float(nu_hi))}
    for label, (a, b) in ranges.items():
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ValueError(f"bad range for {label}: need finite lo < hi, got {a!r}, {b!r}")
    q = p.replace(**{nu: jnp.asarray(nu_lo, dtype=jnp.float64)})
    b = model.find_boundary(q, mu, mu_lo, mu_hi)
    if int(b.flag) != 0 or int(b.kind) != int(BoundaryKind.HOPF):
        raise ValueError(f"no single Hopf point of {model.name!r} in {mu} ∈ [{mu_lo:g}, {mu_hi:g}] at {nu} = {nu_lo:g}")
    mu0 = float(b.value)
    q = q.replace(**{mu: jnp.asarray(mu0)})
    x0 = np.asarray(model.equilibrium(q).state, dtype=float)
    spans = (mu_hi - mu_lo, nu_hi - nu_lo)
    s = _scales(model, q, x0, spans)
    spec = ((mu, nu), "hopf")
    n = model.n_states
    z = jnp.asarray(np.concatenate([x0 / np.asarray(s.x), [mu0 / spans[0], nu_lo / spans[1]]]))
    e_nu = jnp.zeros(n + 2).at[n + 1].set(1.0)
    z, ok, _ = _corrector(model, spec, q, z, e_nu, jnp.asarray(nu_lo / spans[1]), s)
    if not bool(ok):
        raise ValueError(f"the Hopf point at {nu} = {nu_lo:g} could not be polished onto the curve")
    t = _tangent(model, spec, q, z, e_nu, s)

    def point(zz):
        x, mus, jac = _state_jacobian(model, spec, q, zz, s)
        w = np.linalg.eigvals(np.asarray(jac))
        return np.asarray(x), float(mus[0]), float(mus[1]), w

    def corrected(z_from, t_from, sigma):
        return _corrected(model, spec, q, s, z_from, t_from, sigma)

    def l1_at(x, a, c):
        return _l1(model, (mu, nu), q, x, (a, c))

    x, a, c, w = point(z)
    scale = max(float(np.max(np.abs(w))), 1e-300)
    rows = [(a, c, x, _critical_pair(w, scale)[1], l1_at(x, a, c), 0.0)]
    bautin: list[BautinPoint] = []
    h, stop = step, "max_steps"
    while len(rows) < max_steps:
        z_new, t_new, iterations = corrected(z, t, h)
        bad = z_new is None
        if not bad:
            turn = math.acos(float(jnp.clip(t_new @ t, -1.0, 1.0)))
            bad = float(jnp.max(jnp.abs(z_new - z))) > 2.0 * h or turn > MAX_TURN
        if bad:
            h *= 0.5
            if h < 1e-10:
                stop = "step too small"
                break
            continue
        x, a, c, w = point(z_new)
        re, omega = _critical_pair(w, scale)
        if not (abs(re) <= 1e-6 * scale):  # no complex pair (NaN) or none on the axis
            stop = "neutral saddle"
            break
        l1 = l1_at(x, a, c)
        arc = rows[-1][5] + h
        previous = rows[-1][4]
        if math.isfinite(previous) and math.isfinite(l1) and previous * l1 < 0:

            def l1_of(zz, _):
                xs, aa, cc, _ = point(zz)
                return l1_at(xs, aa, cc)

            zz = _locate(model, spec, q, s, z, t, h, l1_of, previous, l1)[1]
            if zz is not None:
                xb, ab, cb, wb = point(zz)
                bautin.append(BautinPoint(ab, cb, xb, _critical_pair(wb, scale)[1]))
        inside = ranges["mu"][0] <= a <= ranges["mu"][1] and ranges["nu"][0] <= c <= ranges["nu"][1]
        if not inside:
            stop = "left the ranges"
            break
        rows.append((a, c, x, omega, l1, arc))
        z, t = z_new, t_new
        if iterations <= 3:
            h = min(max_step, h * 1.5)
    mus, nus, states, omegas, l1s, arcs = (np.array(v) for v in zip(*rows))
    return HopfCurve(
        model=model.name,
        names=(mu, nu),
        units=(model.units[mu], model.units[nu]),
        mu=mus,
        nu=nus,
        state=states.reshape(len(rows), n),
        omega=omegas,
        l1=l1s,
        arclength=arcs,
        bautin=tuple(b for b in bautin if ranges["mu"][0] <= b.mu <= ranges["mu"][1] and ranges["nu"][0] <= b.nu <= ranges["nu"][1]),
        stop=stop,
    )



