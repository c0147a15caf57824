"""Continuation of a :class:`~tetherjax.Model`'s steady states in one parameter:
``model.continue_equilibria(p, name, lo, hi)``.

The branch {(x, μ) : f(x, μ) = 0} is followed by pseudo-arclength continuation
(Keller 1977; Kuznetsov, *Elements of Applied Bifurcation Theory*, 3rd ed., Sec. 10.2;
the scheme of AUTO, MatCont and BifurcationKit) in scaled coordinates z = (x/s_x,
μ/s_μ), s_x the size of the starting state (max |x_i|, one scale for every component),
s_μ = hi − lo, with the residual's rows
scaled by the size of their linear terms at the start (as the engine's Newton,
:mod:`tetherjax._equilibrium.newton`):

- predictor z + h τ along the unit tangent τ, the null vector of [F_z] fixed by the
  bordered system [F_z; τ_prevᵀ] τ = e_{n+1} (so it keeps its orientation);
- corrector: Newton's method on [F(z); τᵀ(z − z_pred)] = 0 (the bordered Jacobian
  [F_z; τᵀ] is regular at regular points and at folds, so a branch that turns back in
  μ is followed through its turning point, where a solve in x at fixed μ fails);
- step control: h grows by 1.5 after a corrector of at most 3 iterations, shrinks by
  half after a failure, a jump (|Δz| > 2h) or a turn of the tangent by more than 30°.

Every accepted point carries the Jacobian's eigenvalues (LAPACK, ``numpy.linalg.eigvals``
on the host) and its stability (every real part negative).  Special points between two
accepted points are located by the secant-bisection (Illinois) on the arclength σ from
the earlier one, each trial point corrected onto the branch:

- a **fold** (turning point, limit point) where the tangent's μ component changes sign:
  τ_μ(σ) = 0;
- a **Hopf point** where the number of eigenvalues with Im ≠ 0 and Re > 0 changes by
  two: Re λ(σ) = 0 for the complex eigenvalue nearest the imaginary axis (with its
  frequency ω = |Im λ| and its first Lyapunov coefficient l1,
  :mod:`tetherjax._criticality.lyapunov`, on the branch's own state).

- a **branch point** (pitchfork, transcritical: another branch crosses this one)
  where the number of real eigenvalues with Re > 0 changes without a fold in the
  step: the real eigenvalue nearest zero through zero.  The continuation goes
  straight on along the branch it follows (switching branches there is not done).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._model.parameters import ModelParams
from .._numerics.linear_solve import solve

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model

NEWTON_STEPS = 8
"""Corrector iterations at most per step."""

NEWTON_RTOL = 1e-12
"""The corrector stops when its step is below NEWTON_RTOL (1 + ‖z‖∞) (scaled units)."""

MAX_TURN = math.radians(30.0)
"""A step whose tangent turns by more than this is retried with half the step."""

LOCATE_RTOL = 1e-12
"""Special points are located to this fraction of the step they lie in."""


class BranchPoint(NamedTuple):
    """A special point of a branch.

    Attributes:
        parameter: the continued parameter's value there (its units).
        state: the steady state there (n,), the model's state units.
        kind: ``"fold"``, ``"hopf"`` or ``"branch"``.
        omega: the Hopf frequency |Im λ| (1/time); NaN at a fold.
        l1: the first Lyapunov coefficient at a Hopf point (1/state², l1 < 0:
            supercritical; :func:`tetherjax.hopf_coefficients` on the branch's own
            state); NaN at a fold.

    Examples:
        >>> import tetherjax as tj
        >>> tj.BranchPoint._fields            # the entries of EquilibriumBranch.folds and .hopf_points
        ('parameter', 'state', 'kind', 'omega', 'l1')
    """

    parameter: float
    state: np.ndarray
    kind: str
    omega: float
    l1: float


@dataclasses.dataclass(frozen=True)
class EquilibriumBranch:
    """A branch of steady states of a model in one parameter.

    Attributes:
        model: the model's name.
        name: the continued parameter.
        unit: its unit.
        parameter: (m,) its value at each point, in the order followed.
        state: (m, n) the steady state at each point.
        stable: (m,) every eigenvalue's real part negative.
        eigenvalues: (m, n) complex, by decreasing real part.
        arclength: (m,) the scaled arclength from the start.
        folds: the folds found (:class:`BranchPoint`).
        hopf_points: the Hopf points found (:class:`BranchPoint`).
        branch_points: where a real eigenvalue crosses zero without a turn (a
            pitchfork or transcritical point: another branch crosses this one there;
            :class:`BranchPoint` of kind ``"branch"``).
        state_names: the model's state names.
        stop: why the continuation stopped (``"left [lo, hi]"``, ``"max_steps"`` or
            ``"step too small"``: the branch ends, e.g. where the steady state
            ceases to exist, or turns too sharply to follow).

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):                       # x' = mu - x, one stable branch x = mu
        ...     return jnp.array([p["mu"] - x[0]])
        ...
        >>> b = tj.Model("line", field, {"mu": 0.0}, equilibrium=lambda p: jnp.array([p["mu"]])).continue_equilibria(
        ...     None, "mu", 0.0, 1.0)
        >>> print(bool(b.stable.all()), f"{b.parameter[-1]:.3f}", b.to_dataset()["steady_state"].dims)
        True 1.000 ('point', 'state')
    """

    model: str
    name: str
    unit: str
    parameter: np.ndarray
    state: np.ndarray
    stable: np.ndarray
    eigenvalues: np.ndarray
    arclength: np.ndarray
    folds: tuple[BranchPoint, ...]
    hopf_points: tuple[BranchPoint, ...]
    state_names: tuple[str, ...]
    stop: str
    branch_points: tuple[BranchPoint, ...] = ()

    def __repr__(self) -> str:
        return (f"EquilibriumBranch({self.model!r}, {self.name!r}, {len(self.parameter)} points, "
                f"folds at {[p.parameter for p in self.folds]}, Hopf at {[p.parameter for p in self.hopf_points]}, "
                f"stop: {self.stop})")  # fmt: skip

    def to_dataset(self):
        """The branch as an ``xarray.Dataset``: dimension ``point`` (the branch in the
        order followed), ``state`` and ``mode`` (the eigenvalues by decreasing real
        part), and ``fold``, ``hopf`` for the special points."""
        import xarray as xr

        n = self.state.shape[1]
        names = list(self.state_names)
        folds = np.array([p.parameter for p in self.folds], dtype=float)
        hopfs = np.array([p.parameter for p in self.hopf_points], dtype=float)

        def states(points):
            return np.array([p.state for p in points], dtype=float).reshape(len(points), n)

        return xr.Dataset(
            {
                self.name: (("point",), self.parameter, {"units": self.unit, "long_name": f"continued parameter {self.name}"}),
                "steady_state": (("point", "state"), self.state, {"long_name": "steady state"}),
                "stable": (("point",), self.stable, {"long_name": "every eigenvalue's real part negative"}),
                "eigenvalue_real": (("point", "mode"), self.eigenvalues.real, {"units": "1/time"}),
                "eigenvalue_imag": (("point", "mode"), self.eigenvalues.imag, {"units": "1/time"}),
                "arclength": (("point",), self.arclength, {"long_name": "scaled pseudo-arclength"}),
                "fold_parameter": (("fold",), folds, {"units": self.unit}),
                "fold_state": (("fold", "state"), states(self.folds)),
                "hopf_parameter": (("hopf",), hopfs, {"units": self.unit}),
                "hopf_state": (("hopf", "state"), states(self.hopf_points)),
                "hopf_omega": (("hopf",), np.array([p.omega for p in self.hopf_points], dtype=float), {"units": "1/time"}),
                "branch_point_parameter": (("branch_point",), np.array([p.parameter for p in self.branch_points], dtype=float),
                                           {"units": self.unit}),
                "hopf_l1": (("hopf",), np.array([p.l1 for p in self.hopf_points], dtype=float),
                            {"long_name": "first Lyapunov coefficient (< 0: supercritical)", "units": "1/state^2"}),
            },
            coords={"state": names, "mode": np.arange(n)},
            attrs={"model": self.model, "parameter": self.name, "stop": self.stop,
                   "method": "pseudo-arclength continuation (tetherjax._continuation.equilibria)"},  # fmt: skip
        )


class _Scales(NamedTuple):
    x: jax.Array  # (n,) state scale
    mu: jax.Array  # (k,) scales of the k continued parameters
    rows: jax.Array  # (n,) residual row scale


Spec = tuple
"""What is continued, static: (parameter names, condition), the condition None for a
branch of steady states (n equations in n + 1 unknowns) or "hopf" for a curve of Hopf
points in two parameters (the steady state's equations and the Hopf test function
Δ_{n-1} of the scaled characteristic polynomial, :mod:`tetherjax._stability.hurwitz`:
n + 1 equations in n + 2 unknowns)."""


def _params(spec: Spec, p: ModelParams, z: jax.Array, s: _Scales, n: int) -> ModelParams:
    names, _ = spec
    return p.replace(**{name: s.mu[i] * z[n + i] for i, name in enumerate(names)})


def _field(model: Model, spec: Spec, p: ModelParams, z: jax.Array, s: _Scales) -> jax.Array:
    """The scaled residual F(z): f(s_x x̃, s_μ μ̃) / rows (n,), and with the "hopf"
    condition the Hopf test function of the Jacobian there (n + 1,)."""
    n = model.n_states
    x = s.x * z[:n]
    q = _params(spec, p, z, s, n)
    residual = model.vector_field(0.0, x, q) / s.rows
    if spec[1] is None:
        return residual
    from .._spectrum.polynomial import _polynomial
    from .._stability.hurwitz import boundary_tests

    jac = jax.jacfwd(lambda y: model.vector_field(0.0, y, q))(x)
    return jnp.concatenate([residual, boundary_tests(_polynomial(jac))[0][None]])


@functools.partial(jax.jit, static_argnums=(0, 1))
def _corrector(model: Model, name: Spec, p: ModelParams, z_pred: jax.Array, border: jax.Array, value: jax.Array, s: _Scales):
    """Newton on [F(z); border·z − value] = 0 from z_pred (the arclength condition
    with border = τ and value = τ·z_pred, or μ fixed with border = e_μ).  Returns
    (z, converged, iterations)."""

    def g(z):
        return jnp.concatenate([_field(model, name, p, z, s), (border @ z - value)[None]])

    def cond(c):
        _, k, done, _ = c
        return (k < NEWTON_STEPS) & ~done

    def body(c):
        z, k, _, _ = c
        jac = jax.jacfwd(g)(z)
        step = solve(jac, g(z))
        finite = jnp.all(jnp.isfinite(step))
        small = finite & (jnp.max(jnp.abs(step)) <= NEWTON_RTOL * (1.0 + jnp.max(jnp.abs(z))))
        z = jnp.where(finite, z - step, z)
        return z, k + 1, small | ~finite, finite

    z, k, done, finite = jax.lax.while_loop(cond, body, (z_pred, jnp.zeros((), jnp.int32), jnp.zeros((), bool), jnp.ones((), bool)))
    residual = jnp.max(jnp.abs(_field(model, name, p, z, s)))
    ok = done & finite & jnp.all(jnp.isfinite(z)) & (residual < 1e-8)
    return z, ok, k


@functools.partial(jax.jit, static_argnums=(0, 1))
def _tangent(model: Model, name: Spec, p: ModelParams, z: jax.Array, previous: jax.Array, s: _Scales):
    """The unit tangent τ: [F_z; previousᵀ] τ = e_last, normalised (so τ·previous > 0)."""
    jac = jax.jacfwd(lambda y: _field(model, name, p, y, s))(z)
    bordered = jnp.concatenate([jac, previous[None, :]], axis=0)
    rhs = jnp.zeros(z.shape[0]).at[-1].set(1.0)
    t = solve(bordered, rhs)
    return t / jnp.sqrt(jnp.sum(t * t))


@functools.partial(jax.jit, static_argnums=(0, 1))
def _state_jacobian(model: Model, name: Spec, p: ModelParams, z: jax.Array, s: _Scales):
    """(x, the continued parameters (k,), ∂f/∂x) in the model's units at the scaled
    point z."""
    n = model.n_states
    x = s.x * z[:n]
    mus = s.mu * z[n : n + len(name[0])]
    q = _params(name, p, z, s, n)
    return x, mus, jax.jacfwd(lambda y: model.vector_field(0.0, y, q))(x)


def _corrected(model: Model, spec: Spec, p: ModelParams, s: _Scales, z_from, t_from, sigma):
    """(z, τ, Newton iterations) of the point at arclength σ from z_from along t_from,
    corrected onto the branch or curve; z and τ None where the corrector fails."""
    zp = z_from + sigma * t_from
    zz, good, k = _corrector(model, spec, p, zp, t_from, t_from @ zp, s)
    if not bool(good):
        return None, None, int(k)
    return zz, _tangent(model, spec, p, zz, t_from, s), int(k)


def _locate(model: Model, spec: Spec, p: ModelParams, s: _Scales, z0, t0, h: float, g, ga: float, gb: float,
            nudges=(0.0,)):  # fmt: skip
    """(σ, z) of the zero of g(z, τ) on the step of length h from z0 along t0 (ga, gb
    its values at the step's ends), by the Illinois method on σ, each trial corrected
    onto the branch or curve; z None where the corrector fails at σ (and at each of
    σ + nudge·h)."""

    def g_of(sigma):
        zz, tt, _ = _corrected(model, spec, p, s, z0, t0, sigma)
        return math.nan if zz is None else g(zz, tt)

    sigma = _illinois(g_of, 0.0, h, ga, gb, LOCATE_RTOL * h)
    for nudge in nudges:
        zz = _corrected(model, spec, p, s, z0, t0, sigma + nudge * h)[0]
        if zz is not None:
            break
    return sigma, zz


def _scales(model: Model, p: ModelParams, x0: np.ndarray, spans) -> _Scales:
    # One scale for every state component, the starting state's size: a component
    # that starts near zero (the Note's along-track offset at low drag) would
    # otherwise make its own growth the arclength and the steps tiny.
    size = np.abs(x0)
    top = float(size.max()) if size.size and size.max() > 0 else 1.0
    sx = np.full_like(size, top)
    jac = np.asarray(jax.jacfwd(lambda y: model.vector_field(0.0, y, p))(jnp.asarray(x0)))
    rows = np.sum(np.abs(jac) * sx[None, :], axis=1)
    rows = np.where(np.isfinite(rows) & (rows > 0), rows, 1.0)
    return _Scales(jnp.asarray(sx), jnp.asarray(np.atleast_1d(np.asarray(spans, dtype=float))), jnp.asarray(rows))


@functools.partial(jax.jit, static_argnums=(0, 1))
def _hopf_l1(model: Model, names: tuple, p: ModelParams, x: jax.Array, mus: jax.Array) -> jax.Array:
    from .._criticality.lyapunov import hopf_coefficients

    q = p.replace(**{name: mus[i] for i, name in enumerate(names)})
    return hopf_coefficients(lambda y: model.vector_field(0.0, y, q), x).l1


def _l1(model: Model, names, p: ModelParams, x: np.ndarray, mus) -> float:
    """l1 at the Hopf point x with the continued parameters at ``mus`` (NaN where the
    pair is not simple)."""
    names = (names,) if isinstance(names, str) else tuple(names)
    return float(_hopf_l1(model, names, p, jnp.asarray(x), jnp.atleast_1d(jnp.asarray(mus, dtype=jnp.float64))))


def _ordered(w: np.ndarray) -> np.ndarray:
    return w[np.lexsort((-w.imag, -w.real))]


def _complex_unstable(w: np.ndarray, scale: float) -> int:
    return int(np.sum((np.abs(w.imag) > 1e-9 * scale) & (w.real > 0)))


def _real_unstable(w: np.ndarray, scale: float) -> int:
    return int(np.sum((np.abs(w.imag) <= 1e-9 * scale) & (w.real > 0)))


def _critical_real(w: np.ndarray, scale: float) -> float:
    """The real eigenvalue nearest zero."""
    real = np.abs(w.imag) <= 1e-9 * scale
    if not real.any():
        return float("nan")
    r = w.real[real]
    return float(r[np.argmin(np.abs(r))])


def _critical_pair(w: np.ndarray, scale: float) -> tuple[float, float]:
    """(Re λ, |Im λ|) of the complex eigenvalue nearest the imaginary axis; NaN where
    there is none."""
    complex_ = np.abs(w.imag) > 1e-9 * scale
    if not complex_.any():
        return math.nan, math.nan
    c = w[complex_]
    k = int(np.argmin(np.abs(c.real)))
    return float(c.real[k]), float(abs(c.imag[k]))


def _illinois(fn, a: float, b: float, fa: float, fb: float, tol: float, steps: int = 80) -> float:
    """A zero of fn in [a, b] (fa, fb of opposite signs) by the Illinois method."""
    side = 0
    c = a
    for _ in range(steps):
        c = (a * fb - b * fa) / (fb - fa)
        if not (min(a, b) < c < max(a, b)):
            c = 0.5 * (a + b)
        fc = fn(c)
        if not math.isfinite(fc) or abs(b - a) <= tol:
            return c
        if fc == 0.0:
            return c
        if (fc > 0) == (fb > 0):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
    return c


def continue_equilibria(
    model: Model,
    p: ModelParams,
    name: str,
    lo: float,
    hi: float,
    *,
    step: float = 0.005,
    max_step: float = 0.05,
    max_steps: int = 2000,
    start: Any = None,
    progress: Any = None,
) -> EquilibriumBranch:
    """Follow the steady states of ``model`` in parameter ``name`` from ``lo`` while it
    stays in [lo, hi], through folds, with folds and Hopf points located (module
    docstring).

    Args:
        model: a :class:`~tetherjax.Model`.
        p: its parameters (scalars; ``model.params(...)``, or None for the defaults);
            ``name``'s value is ignored.
        name: the parameter to continue in.
        lo, hi: the parameter's range; the branch starts at the model's steady state at
            ``lo`` (its closed form or Newton) and heads towards ``hi``.
        step, max_step: the first and the largest step, in units of hi − lo (scaled
            arclength).
        max_steps: accepted points at most.
        start: optional steady state at ``lo`` (n,) to start from instead of the
            model's own (e.g. another branch's).
        progress: optional callable ``progress(points, parameter)`` after each point.

    Returns:
        :class:`EquilibriumBranch`.

    Raises:
        ValueError: bad bracket, unknown parameter, non-scalar parameters, or no steady
            state at ``lo``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):                       # x' = -mu - x**2: a fold at mu = 0
        ...     return jnp.array([-p["mu"] - x[0] ** 2])
        ...
        >>> m = tj.Model("fold", field, {"mu": -1.0}, initial_guess=lambda p: jnp.ones(1))
        >>> b = m.continue_equilibria(m.params(), "mu", -1.0, 1.0)
        >>> f = b.folds[0]
        >>> print(f"fold at mu = {abs(f.parameter):.12f}, x = {abs(f.state[0]):.6f}; stop: {b.stop}")
        fold at mu = 0.000000000000, x = 0.000000; stop: left [lo, hi]
    """
    if p is None:
        p = model.params()
    if name not in model.names:
        raise ValueError(f"{name!r} is not a parameter of {model.name!r}; parameters are {', '.join(model.names)}")
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"bad range for {name}: need finite lo < hi, got {lo!r}, {hi!r}")
    if p.shape != ():
        raise ValueError("continue_equilibria follows one branch: give scalar parameters")
    if not (0 < step <= max_step):
        raise ValueError(f"need 0 < step <= max_step, got step = {step!r}, max_step = {max_step!r}")
    q = p.replace(**{name: jnp.asarray(lo, dtype=jnp.float64)})
    if start is None:
        eq = model.equilibrium(q)
        if not bool(eq.valid):
            raise ValueError(f"{model.name!r} has no steady state at {name} = {lo:g} (the start of the branch)")
        x0 = np.asarray(eq.state, dtype=float)
    else:
        x0 = np.asarray(start, dtype=float).reshape(model.n_states)
    span = hi - lo
    s = _scales(model, q, x0, span)
    spec = ((name,), None)
    n = model.n_states
    z = jnp.asarray(np.concatenate([x0 / np.asarray(s.x), [lo / span]]))
    e_mu = jnp.zeros(n + 1).at[n].set(1.0)
    # Polish the start on the branch (μ fixed at lo).
    z, ok, _ = _corrector(model, spec, q, z, e_mu, jnp.asarray(lo / span), s)
    if not bool(ok):
        raise ValueError(f"the start at {name} = {lo:g} is not a steady state that Newton can polish")
    t = _tangent(model, spec, q, z, e_mu, s)

    def point(zz):
        x, mus, jac = jax.device_get(_state_jacobian(model, spec, q, zz, s))
        mu = float(mus[0])
        w = np.linalg.eigvals(np.asarray(jac))
        return np.asarray(x), float(mu), _ordered(w)

    def corrected(z_from, t_from, sigma):
        return _corrected(model, spec, q, s, z_from, t_from, sigma)

    arcs = [0.0]
    x, mu, w = point(z)
    params, states, eigs = [mu], [x], [w]
    folds: list[BranchPoint] = []
    hopfs: list[BranchPoint] = []
    branches: list[BranchPoint] = []
    h = step
    stop = "max_steps"
    radius = max(float(np.max(np.abs(w))), 1e-300)
    while len(params) < max_steps:
        z_new, t_new, iterations = corrected(z, t, h)
        if z_new is not None:
            turn = float(jnp.clip(t_new @ t, -1.0, 1.0))
            jump = float(jnp.max(jnp.abs(z_new - z)))
        if z_new is None or jump > 2.0 * h or math.acos(turn) > MAX_TURN:
            h *= 0.5
            if h < 1e-10:
                stop = "step too small"
                break
            continue
        x_new, mu_new, w_new = point(z_new)
        arc = arcs[-1] + h
        radius = max(radius, float(np.max(np.abs(w_new))))
        # Special points in this step, located and stored on the branch in order
        # before the step's end point (so that stability changes exactly there).
        special: list = []
        def locate(g, ga, gb, nudges=(0.0,)):
            return _locate(model, spec, q, s, z, t, h, g, ga, gb, nudges)

        if np.sign(float(t[n])) != np.sign(float(t_new[n])) and float(t[n]) != 0.0:
            sigma, zz = locate(lambda zz, tt: float(tt[n]), float(t[n]), float(t_new[n]))
            if zz is not None:
                xf, muf, wf = point(zz)
                folds.append(BranchPoint(muf, xf, "fold", float("nan"), float("nan")))
                special.append((sigma, xf, muf, wf))
        turned = bool(special)  # a fold in this step: its real eigenvalue crossed there
        if not turned and _real_unstable(w, radius) != _real_unstable(w_new, radius):
            ra, rb = _critical_real(w, radius), _critical_real(w_new, radius)
            if math.isfinite(ra) and math.isfinite(rb) and ra * rb <= 0:
                # The bordered Jacobian is singular at a branch point itself (F_x and
                # F_μ both have the null direction): correct just beside it.
                sigma, zz = locate(lambda zz, tt: _critical_real(point(zz)[2], radius), ra, rb,
                                   nudges=(0.0, 1e-12, -1e-12, 1e-9, -1e-9))  # fmt: skip
                if zz is not None:
                    xr, mur, wr = point(zz)
                    branches.append(BranchPoint(mur, xr, "branch", float("nan"), float("nan")))
                    special.append((sigma, xr, mur, wr))
        if _complex_unstable(w, radius) != _complex_unstable(w_new, radius):
            ra, rb = _critical_pair(w, radius)[0], _critical_pair(w_new, radius)[0]
            if math.isfinite(ra) and math.isfinite(rb) and ra * rb <= 0:
                sigma, zz = locate(lambda zz, tt: _critical_pair(point(zz)[2], radius)[0], ra, rb)
                if zz is not None:
                    xh, muh, wh = point(zz)
                    omega = _critical_pair(wh, radius)[1]
                    hopfs.append(BranchPoint(muh, xh, "hopf", omega, _l1(model, name, q, xh, muh)))
                    special.append((sigma, xh, muh, wh))
        for sigma, xs_, mus_, ws_ in sorted(special, key=lambda item: item[0]):
            if lo <= mus_ <= hi:
                arcs.append(arc - h + sigma)
                params.append(mus_), states.append(xs_), eigs.append(ws_)
        if not (lo <= mu_new <= hi):
            # The point where the branch leaves the range: μ fixed at the bound.
            bound = hi if mu_new > hi else lo
            zb, good, _ = _corrector(model, spec, q, z_new, e_mu, jnp.asarray(bound / span), s)
            if bool(good) and float(jnp.max(jnp.abs(zb - z))) <= 2.0 * h:
                xb, mub, wb = point(zb)
                arcs.append(arc - h + float(jnp.sqrt(jnp.sum((zb - z) ** 2))))
                params.append(mub), states.append(xb), eigs.append(wb)
            stop = "left [lo, hi]"
            break
        z, t, w = z_new, t_new, w_new
        arcs.append(arc)
        params.append(mu_new), states.append(x_new), eigs.append(w_new)
        if progress is not None:
            progress(len(params), mu_new)
        if iterations <= 3:
            h = min(max_step, h * 1.5)
    eigenvalues = np.array(eigs)
    return EquilibriumBranch(
        model=model.name,
        name=name,
        unit=model.units[name],
        parameter=np.array(params),
        state=np.array(states),
        stable=np.all(eigenvalues.real < 0, axis=-1),
        eigenvalues=eigenvalues,
        arclength=np.array(arcs),
        folds=tuple(folds),
        hopf_points=tuple(hopfs),
        branch_points=tuple(branches),
        state_names=tuple(model.state_names),
        stop=stop,
    )
