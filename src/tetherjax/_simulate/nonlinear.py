"""Nonlinear time-domain simulation of Eqs. (1)-(8) of Onoda & Watanabe, and the growth
rates measured from it.

The linear analysis (Eqs. (15)-(17), :mod:`tetherjax._spectrum.quartic`) predicts that the
least stable mode's amplitude grows as exp(Re s t).  This module integrates the full
nonlinear equations (:func:`tetherjax.vector_field`, the one implementation of them)
with diffrax, so that prediction can be checked and followed to where it stops: the
tether going slack (l <= l0, where the model of Eq. (3) leaves its assumptions).

Numerics, and why:

- **Deviation form.**  The state is X ~ 1e5 m while the swinging starts at ~1 m.
  Integrating y directly would make the absolute tolerance act on 1e5-sized numbers and
  the growth of a 1-m deviation would drown in it.  The solver integrates the deviation
  dy = y - y_s with d(dy)/dt = f(y_s + dy) - f(y_s); f(y_s) vanishes at the steady state
  up to round-off (~5e-16 m/s² for the Note's example, left by the ~0.1 m/s² gravity-
  gradient, tension and drag terms that balance there), and subtracting it makes dy = 0
  an exact fixed point, so that tolerances apply to the deviation itself.  (Added to the
  state, a 1-m deviation keeps ~11 significant digits.)
- **Scaled units.**  Time in 1/ω, lengths in l0, velocities in l0 ω: every term of the
  scaled equations is of order one (as in :mod:`tetherjax._linearisation.state_matrix`).  Inputs and
  results are in SI.
- **Solver.**  Tsit5 (5th order, embedded error estimate) with a PID step-size
  controller; Dopri8 is available for tight tolerances.  The fast (mostly radial) mode
  has a period of ~440 s and limits the step even when it is not excited.
- **Slack tether.**  A diffrax event on l/l0 - 1 (root-found in time) stops the run
  where the tether goes slack; the solution is flagged and NaN after that time.
- **Measuring growth.**  :func:`measure_growth_rate` fits log amplitude against time:
  by default the amplitude of the linear mode in the deviation (modal projection, no
  oscillation to average out), or, model-free, the peaks of the distance from the
  steady position.  :func:`linear_departure` finds where the local rate leaves the
  linear one.
- **Guards.**  :func:`tolerance_check` compares a run with a rerun at tighter
  tolerances (the CLI does this at 100x); :func:`jacobi_change` is the Jacobi-like
  integral, conserved without drag, for checking the integration in that limit.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._model.dynamics import vector_field
from .._equilibrium.steady_state import equilibrium, inputs_valid
from .._model.params import PAPER, Params
from .._spectrum.quartic import eigenmodes

SOLVERS = ("tsit5", "dopri5", "dopri8")
"""Names accepted by ``solver=`` (diffrax's Tsit5, Dopri5, Dopri8)."""

ADJOINTS = ("recursive", "direct")
"""Names accepted by ``adjoint=``: diffrax's RecursiveCheckpointAdjoint (reverse mode,
checkpointed; the default) or DirectAdjoint (forward and reverse mode)."""

MODE_NAMES = ("least_stable", "fast", "slow")
"""Names accepted wherever a mode is chosen, beside an index 0..3 into
:func:`tetherjax.eigenvalues` (0, 1: fast mode pair; 2, 3: slow mode pair)."""


class Solution(NamedTuple):
    """A nonlinear trajectory (or a batch of them), in SI units.

    Batch dimensions ``...`` are the broadcast shape of the parameters, the initial
    state and ``t_final``.

    Attributes:
        ts: requested output times (s), shape (..., n).
        states: the state (X, Z, Ẋ, Ż) (m, m/s) at ``ts``, shape (..., n, 4); NaN after
            the run stopped at a slack tether, and everywhere where ``valid`` is False.
        deviation: states - steady state (x, z, ẋ, ż), shape (..., n, 4), as integrated
            (without the cancellation of subtracting 1e5-m numbers).
        t_end: time (s) at which the run ended: ``t_final``, or the time the tether went
            slack, or where the solver gave up; shape (...).
        deviation_end: the deviation at ``t_end``, shape (..., 4).
        result: diffrax's result code (``diffrax.RESULTS``), integer, shape (...); 0 is
            success, see :func:`result_message`.
        successful: True where the solver reached ``t_final`` or stopped at the slack
            event, on valid input (False: invalid input, or the solver gave up, e.g.
            after ``max_steps``; see ``result``).
        slack: True where the tether went slack (l <= l0) during the run.
        t_slack: time (s) at which it went slack, NaN where it did not.
        num_steps: solver steps taken (accepted and rejected), shape (...).
        num_rejected_steps: rejected steps, shape (...).
        valid: True where the input is physical: a steady state exists, the initial
            state, ``t_final`` > 0 and ``ts`` are finite.  Elsewhere every array is NaN.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()                                    # unstable: the swing grows
        >>> sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), 5 * 5325.0, num_points=201)
        >>> print(sol.ts.shape, sol.deviation.shape, bool(sol.slack))
        (201,) (201, 4) False
    """

    ts: jax.Array
    states: jax.Array
    deviation: jax.Array
    t_end: jax.Array
    deviation_end: jax.Array
    result: jax.Array
    successful: jax.Array
    slack: jax.Array
    t_slack: jax.Array
    num_steps: jax.Array
    num_rejected_steps: jax.Array
    valid: jax.Array


def result_message(code: int) -> str:
    """The name of a diffrax result code, e.g. ``"successful"``, ``"event_occurred"``
    or ``"max_steps_reached"``.

    Args:
        code: ``Solution.result`` (an int).

    Returns:
        The result's name.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()                                    # unstable: the swing grows
        >>> sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), 5 * 5325.0, num_points=201)
        >>> tj.result_message(int(sol.result))
        'successful'
    """
    import diffrax

    for name, item in diffrax.RESULTS._name_to_item.items():  # noqa: SLF001
        if int(item._value) == int(code):  # noqa: SLF001
            return name
    return f"unknown result {int(code)}"


def steady_state_vector(p: Params) -> jax.Array:
    """The steady state (X_s, Z_s, 0, 0) of Eqs. (10)-(13) as a state, shape
    ``p.shape + (4,)`` (NaN where none exists)."""
    eq = equilibrium(p)
    zero = jnp.zeros_like(eq.X)
    return jnp.stack([eq.X, eq.Z, zero, zero], axis=-1)


# --------------------------------------------------------------------------- modes
#
# Everything modal goes through one jitted `modal_basis` per parameter shape and mode:
# the spectrum (an unrolled Bairstow kernel) is the costly part to compile, and the
# helpers below (initial states, mode amplitudes, linear responses, comparisons) then
# share it instead of each compiling their own copy.


class ModalBasis(NamedTuple):
    """The linear modes at each parameter point, for projecting and building motions.

    Attributes:
        values: eigenvalues s_k (1/s), shape S + (4,), as :func:`tetherjax.eigenvalues`.
        vectors: eigenvectors V (columns), shape S + (4, 4), as :func:`tetherjax.eigenmodes`.
        inverse: V⁻¹, shape S + (4, 4): modal coordinates q = V⁻¹ dy.
        index: the chosen mode's column, int, shape S.
        steady: the steady state (X_s, Z_s, 0, 0), shape S + (4,).
    """

    values: jax.Array
    vectors: jax.Array
    inverse: jax.Array
    index: jax.Array
    steady: jax.Array


def broadcast_params(p: Params, shape: tuple[int, ...] = ()) -> Params:
    """``p`` with every field a float64 array of the broadcast of ``p.shape`` and
    ``shape``."""
    p = p.broadcast()
    shape = jnp.broadcast_shapes(p.shape, tuple(shape))
    return Params.tree_unflatten(None, [jnp.broadcast_to(v, shape) for v in p.tree_flatten()[0]])


def _check_mode(mode: int | str) -> int | str:
    if isinstance(mode, str):
        if mode in MODE_NAMES:
            return mode
    elif isinstance(mode, (int, np.integer)) and 0 <= int(mode) <= 3:
        return int(mode)
    raise ValueError(f"mode = {mode!r}: expected an index 0..3 or one of {MODE_NAMES}")


@functools.partial(jax.jit, static_argnames=("mode",))
def _modal_basis(p: Params, mode: int | str) -> ModalBasis:
    vals, vecs = eigenmodes(p)
    if mode == "least_stable":
        real = jnp.real(vals)
        index = jnp.argmax(jnp.where(jnp.isnan(real), -jnp.inf, real), axis=-1)
    else:
        column = {"fast": 0, "slow": 2}.get(mode, mode)
        index = jnp.full(p.shape, column, dtype=int)
    eq = equilibrium(p)
    zero = jnp.zeros_like(eq.X)
    steady = jnp.stack([eq.X, eq.Z, zero, zero], axis=-1)
    return ModalBasis(vals, vecs, jnp.linalg.inv(vecs), index, steady)


def modal_basis(p: Params, mode: int | str = "least_stable", shape=()) -> ModalBasis:
    """The :class:`ModalBasis` of ``p`` (broadcast to ``shape``) with ``mode`` chosen:
    an index 0..3 into :func:`tetherjax.eigenvalues` (0, 1: the fast, mostly radial
    pair; 2, 3: the slow, mostly along-track pair), ``"least_stable"``, ``"fast"``
    or ``"slow"``.  NaN where no steady state exists."""
    return _modal_basis(broadcast_params(p, shape), _check_mode(mode))


def steady_state_vector(p: Params) -> jax.Array:
    """The steady state (X_s, Z_s, 0, 0) of Eqs. (10)-(13) as a state, shape
    ``p.shape + (4,)`` (NaN where none exists)."""
    eq = equilibrium(p)
    zero = jnp.zeros_like(eq.X)
    return jnp.stack([eq.X, eq.Z, zero, zero], axis=-1)


def _ellipse_semi_major(u: jax.Array) -> jax.Array:
    """Semi-major axis of the ellipse Re(e^{iφ} u), φ in [0, 2π), traced by a complex
    2-vector u (..., 2): max_φ |Re(e^{iφ} u)|² = ½ (|u|² + |uᵀu|)."""
    norm2 = jnp.sum(jnp.abs(u) ** 2, axis=-1)
    return jnp.sqrt(0.5 * (norm2 + jnp.abs(jnp.sum(u * u, axis=-1))))


def _chosen(basis: ModalBasis):
    """The chosen mode's eigenvalue (S) and eigenvector (S + (4,))."""
    value = jnp.take_along_axis(basis.values, basis.index[..., None], axis=-1)[..., 0]
    vector = jnp.take_along_axis(basis.vectors, basis.index[..., None, None], axis=-1)[..., 0]
    return value, vector


@jax.jit
def _initial_kernel(basis: ModalBasis, amplitude, phase):
    _, v = _chosen(basis)
    shape = jnp.broadcast_shapes(basis.index.shape, amplitude.shape, phase.shape)
    v = jnp.broadcast_to(v, shape + (4,))
    pos = v[..., :2]
    start = -0.5 * jnp.angle(jnp.sum(pos * pos, axis=-1)) + jnp.broadcast_to(phase, shape)
    rotor = jax.lax.complex(jnp.cos(start), jnp.sin(start))
    scale = jnp.broadcast_to(amplitude, shape) / _ellipse_semi_major(pos)
    offset = jnp.real(rotor[..., None] * v) * scale[..., None]
    return jnp.broadcast_to(basis.steady, shape + (4,)) + offset


def initial_from_mode(
    p: Params, mode: int | str = "least_stable", amplitude: Any = 1.0, phase: Any = 0.0
) -> jax.Array:
    """A state on the linear eigenmode ``mode``: the steady state plus Re(c v) with v
    the eigenvector of :func:`tetherjax.eigenmodes`.

    The complex factor c is chosen so that the position part (x, z) of the motion
    Re(c e^{st} v) traces an ellipse of semi-major axis ``amplitude`` at t = 0 and
    starts at the end of its major axis, advanced by ``phase`` radians.

    Args:
        p: parameters; fields broadcast together.
        mode: index 0..3 into :func:`tetherjax.eigenvalues`, or ``"least_stable"``,
            ``"fast"`` (the mostly radial pair), ``"slow"`` (the mostly along-track pair).
        amplitude: semi-major axis of the (x, z) ellipse (m); broadcasts with ``p``.
        phase: phase along the ellipse (rad); broadcasts with ``p``.

    Returns:
        State (X, Z, Ẋ, Ż) of shape ``p.shape + (4,)`` (SI); NaN where no steady state.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> x0 = tj.initial_from_mode(p, amplitude=1.0)              # 1-m swing on the unstable mode
        >>> eq = tj.equilibrium(p)
        >>> print(x0.shape, f"{float(tj.mode_amplitude(p, (x0 - jnp.array([eq.X, eq.Z, 0.0, 0.0]))[None])[0]):.6f} m")
        (4,) 1.000000 m
    """
    return _initial_kernel(
        modal_basis(p, mode),
        jnp.asarray(amplitude, dtype=jnp.float64),
        jnp.asarray(phase, dtype=jnp.float64),
    )


@jax.jit
def initial_from_offset(p: Params, offset: Any) -> jax.Array:
    """The steady state plus an arbitrary ``offset`` (x, z, ẋ, ż) (m, m/s), shape
    (..., 4) broadcasting with ``p.shape + (4,)``.

    Args:
        p: parameters.
        offset: (x, z, ẋ, ż) from the steady state (m, m/s), shape ``(..., 4)``.

    Returns:
        The state (X, Z, Ẋ, Ż) (m, m/s), shape ``p.shape + (4,)`` broadcast with ``offset``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> x0 = tj.initial_from_offset(p, jnp.array([1.0, 0.0, 0.0, 0.0]))   # 1 m above the steady state
        >>> eq = tj.equilibrium(p)
        >>> print(f"{float(x0[0] - eq.X):.1f} m")
        1.0 m
    """
    ys = steady_state_vector(p.broadcast())
    offset = jnp.asarray(offset, dtype=jnp.float64)
    shape = jnp.broadcast_shapes(ys.shape, offset.shape)
    return jnp.broadcast_to(ys, shape) + jnp.broadcast_to(offset, shape)


@jax.jit
def _mode_amplitude_kernel(basis: ModalBasis, deviation: jax.Array) -> jax.Array:
    shape = basis.index.shape
    n = deviation.shape[-2]
    dev = jnp.broadcast_to(deviation, shape + (n, 4)).astype(basis.inverse.dtype)
    q = jnp.einsum("...ij,...nj->...ni", basis.inverse, dev)  # modal coordinates
    q_j = jnp.take_along_axis(q, basis.index[..., None, None], axis=-1)[..., 0]
    _, v = _chosen(basis)
    return 2.0 * jnp.abs(q_j) * _ellipse_semi_major(v[..., :2])[..., None]


def mode_amplitude(p: Params, deviation: jax.Array, mode: int | str = "least_stable") -> jax.Array:
    """Amplitude (m) of one linear mode in a deviation from the steady state.

    The deviation is expanded on the eigenvectors, dy = Σ_k q_k v_k (complex modal
    coordinates q = V⁻¹ dy); for a real dy the pair (j, j̄) contributes 2 Re(q_j v_j),
    whose (x, z) part is an ellipse of semi-major axis 2 |q_j| a(v_j).  That is the
    amplitude returned.  In the linear theory it is exactly a0 exp(Re s_j t), without
    oscillation, whatever the other modes do; in the nonlinear motion it is the
    projection on the linear mode.

    Args:
        p: parameters, broadcasting with ``deviation.shape[:-2]``.
        deviation: (x, z, ẋ, ż) (m, m/s) at n times, shape ``S + (n, 4)``.
        mode: as in :func:`initial_from_mode`.

    Returns:
        Semi-major axis (m), shape ``S + (n,)``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> eq = tj.equilibrium(p)
        >>> deviation = tj.initial_from_mode(p, amplitude=2.5) - jnp.array([eq.X, eq.Z, 0.0, 0.0])
        >>> tj.mode_amplitude(p, deviation[None]).round(6)           # shape (n, 4) in, (n,) out
        Array([2.5], dtype=float64)
    """
    deviation = jnp.asarray(deviation, dtype=jnp.float64)
    return _mode_amplitude_kernel(modal_basis(p, mode, deviation.shape[:-2]), deviation)


@jax.jit
def _linear_response_kernel(basis: ModalBasis, deviation0, ts):
    shape = basis.index.shape
    dy0 = jnp.broadcast_to(deviation0, shape + (4,)).astype(basis.inverse.dtype)
    q0 = jnp.einsum("...ij,...j->...i", basis.inverse, dy0)
    t = ts.astype(basis.values.dtype).reshape((1,) * len(shape) + (-1, 1))
    growth = jnp.exp(basis.values[..., None, :] * t)
    return jnp.real(jnp.einsum("...ij,...nj->...ni", basis.vectors, q0[..., None, :] * growth))


def linear_response(p: Params, deviation0: Any, ts: Any) -> jax.Array:
    """The linearized motion, Eqs. (15)-(16), from ``deviation0`` at t = 0:

        dy(t) = exp(A t) dy0 = V diag(e^{s_k t}) V⁻¹ dy0,

    from :func:`tetherjax.eigenmodes` (V: eigenvectors, s_k: eigenvalues).  For a start
    on one mode (:func:`initial_from_mode`) it is the eigenvector's motion Re(c e^{st} v),
    the Note's Fig. 2.

    Args:
        p: parameters, broadcasting with ``deviation0.shape[:-1]``.
        deviation0: (x, z, ẋ, ż) at t = 0 (m, m/s), shape ``S + (4,)``.
        ts: times (s), shape (n,).

    Returns:
        Deviation at ``ts``, shape ``S + (n, 4)`` (NaN where no steady state).

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> ts = jnp.array([0.0, 1000.0])
        >>> dev = tj.linear_response(p, jnp.array([1.0, 0.0, 0.0, 0.0]), ts)
        >>> dev.shape
        (2, 4)
        >>> print(dev[0].round(12))
        [ 1.  0. -0. -0.]
    """
    deviation0 = jnp.asarray(deviation0, dtype=jnp.float64)
    basis = modal_basis(p, "least_stable", deviation0.shape[:-1])
    return _linear_response_kernel(basis, deviation0, jnp.asarray(ts, dtype=jnp.float64))


# ----------------------------------------------------------------------- the solve


def _safe_params(p: Params, ok: jax.Array) -> Params:
    """Double-where: invalid points integrate the Note's example instead (and are masked
    afterwards), so that one bad point neither stalls a batch nor poisons gradients."""
    fields = [jnp.where(ok, v, PAPER[f]) for f, v in zip(p.fields, p.tree_flatten()[0])]
    return Params.tree_unflatten(None, fields)


def _scaled_field(tau, u, args):
    """d u / dτ in scaled units: u = dy / (l0, l0, l0 ω, l0 ω), τ = ω t."""
    p, ys, scale, f_s = args
    return (vector_field(tau, ys + scale * u, p) - f_s) / (p.omega * scale)


def _slack_margin(t, y, args, **kwargs):
    """l / l0 - 1: positive while the tether is taut, Eq. (3)."""
    del t, kwargs
    p, ys, scale, _ = args
    pos = ys[:2] / p.l0 + y[:2]
    return jnp.sqrt(pos[0] ** 2 + pos[1] ** 2) - 1.0


def _make_solver(name: str):
    import diffrax

    table = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8}
    if name not in table:
        raise ValueError(f"solver = {name!r}: expected one of {SOLVERS}")
    return table[name]()


def _make_adjoint(name: str):
    import diffrax

    if name == "recursive":
        return diffrax.RecursiveCheckpointAdjoint()
    if name == "direct":
        return diffrax.DirectAdjoint()
    raise ValueError(f"adjoint = {name!r}: expected one of {ADJOINTS}")


def _solve_one(p, y0, t_final, ts, rtol, atol, *, solver, max_steps, stop_on_slack,
               progress, adjoint):
    """One trajectory; every array argument is unbatched (scalars, (4,), (n,))."""
    import diffrax
    import optimistix as optx

    eq = equilibrium(p)
    ok = (
        eq.valid
        & inputs_valid(p)
        & jnp.all(jnp.isfinite(y0))
        & jnp.isfinite(t_final)
        & (t_final > 0)
        & jnp.all(jnp.isfinite(ts))
        & (ts[0] >= 0)
        & (ts[-1] <= t_final)
        & jnp.all(ts[1:] >= ts[:-1])
    )
    ps = _safe_params(p, ok)
    ys = steady_state_vector(ps)
    dy0 = jnp.where(ok, y0 - steady_state_vector(p), 0.0)
    t1 = jnp.where(ok, t_final, 1.0)
    ts_requested = ts
    ts = jnp.where(ok, ts, jnp.linspace(0.0, 1.0, ts.shape[0]))
    w = ps.omega
    scale = jnp.stack([ps.l0, ps.l0, ps.l0 * w, ps.l0 * w])
    args = (ps, ys, scale, vector_field(0.0, ys, ps))
    u0 = dy0 / scale
    # Default atol: rtol times the initial deviation (scaled), i.e. control relative to
    # the starting amplitude; the floor keeps a run started exactly at rest well-posed.
    atol_scaled = jnp.where(jnp.isnan(atol), rtol * jnp.max(jnp.abs(u0)), atol / ps.l0)
    atol_scaled = jnp.maximum(atol_scaled, 1e-300)
    controller = diffrax.PIDController(rtol=rtol, atol=atol_scaled)
    event = None
    if stop_on_slack:
        event = diffrax.Event(
            _slack_margin, optx.Bisection(rtol=1e-12, atol=1e-12), direction=False
        )
    meter = diffrax.TqdmProgressMeter(refresh_steps=200) if progress else diffrax.NoProgressMeter()
    saveat = diffrax.SaveAt(
        subs=[diffrax.SubSaveAt(ts=ts * w), diffrax.SubSaveAt(t1=True)]
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_scaled_field),
        _make_solver(solver),
        0.0,
        t1 * w,
        None,
        u0,
        args,
        saveat=saveat,
        stepsize_controller=controller,
        adjoint=_make_adjoint(adjoint),
        event=event,
        max_steps=max_steps,
        throw=False,
        progress_meter=meter,
    )
    u_ts, u_end = sol.ys
    code = sol.result._value  # noqa: SLF001
    event_hit = code == diffrax.RESULTS.event_occurred._value  # noqa: SLF001
    succeeded = ok & ((code == diffrax.RESULTS.successful._value) | event_hit)  # noqa: SLF001
    saved = jnp.isfinite(sol.ts[0]) & ok
    dev = jnp.where(saved[:, None], u_ts * scale[None, :], jnp.nan)
    t_end = jnp.where(ok, sol.ts[1][0] / w, jnp.nan)
    dev_end = jnp.where(ok, u_end[0] * scale, jnp.nan)
    if stop_on_slack:
        # A start with a slack tether has no sign change for the event to see: flag it
        # at t = 0 and keep only the initial sample.
        slack_at_start = ok & (_slack_margin(0.0, u0, args) <= 0)
        dev = jnp.where(slack_at_start & (ts[:, None] > 0), jnp.nan, dev)
        t_end = jnp.where(slack_at_start, 0.0, t_end)
        dev_end = jnp.where(slack_at_start, dy0, dev_end)
        succeeded = succeeded | slack_at_start
        slack = (succeeded & event_hit) | slack_at_start
        t_slack = jnp.where(slack, t_end, jnp.nan)
    else:
        # Without the event only the output grid is seen: a brief slack spell between
        # two samples can be missed.
        pos = ys[None, :2] + dev[:, :2]
        taut = jnp.sqrt(pos[:, 0] ** 2 + pos[:, 1] ** 2) > ps.l0
        first = jnp.argmax(~taut & saved)
        slack = ok & jnp.any(~taut & saved)
        t_slack = jnp.where(slack, ts[first], jnp.nan)
    return Solution(
        ts=ts_requested,
        states=jnp.where(ok, steady_state_vector(p), jnp.nan)[None, :] + dev,
        deviation=dev,
        t_end=t_end,
        deviation_end=dev_end,
        result=code,
        successful=succeeded,
        slack=slack,
        t_slack=t_slack,
        num_steps=sol.stats["num_steps"],
        num_rejected_steps=sol.stats["num_rejected_steps"],
        valid=ok,
    )


def _check_grid(ts: jax.Array, t_final: jax.Array) -> None:
    """Raise on a concrete output grid that is not increasing inside [0, t_final];
    traced values are checked inside the kernel instead (NaN and ``valid`` False)."""
    try:
        grid, end = np.asarray(ts), np.asarray(t_final)
    except jax.errors.TracerArrayConversionError:
        return
    if not (grid[0] >= 0 and np.all(np.diff(grid) >= 0) and np.all(grid[-1] <= end)):
        raise ValueError(
            f"ts = [{grid[0]:g} ... {grid[-1]:g}] s must be non-decreasing inside "
            f"[0, t_final] (t_final = {end} s)"
        )


def simulate(
    p: Params,
    initial: Any,
    t_final: Any,
    *,
    ts: Any = None,
    num_points: int = 1001,
    rtol: Any = 1e-9,
    atol: Any = None,
    solver: str = "tsit5",
    max_steps: int = 200_000,
    stop_on_slack: bool = True,
    progress: bool = False,
    adjoint: str = "recursive",
) -> Solution:
    """Integrate the nonlinear equations of motion (1)-(8) from ``initial``.

    The equations are those of :func:`tetherjax.vector_field`; the solver integrates the
    deviation from the steady state in units of 1/ω and l0 (see the module docstring).
    Batched inputs (broadcasting ``p.shape``, ``initial.shape[:-1]`` and ``t_final``'s
    shape) give a batch of trajectories in one call; the function also works under
    ``jax.jit`` and ``jax.vmap``.  The arguments are normalised to float64 arrays before
    the compiled kernel is called, so repeated calls with new values (parameters,
    tolerances, durations) of the same shapes reuse one compilation.  Differentiable in reverse mode
    (``adjoint="recursive"``, diffrax's RecursiveCheckpointAdjoint) or in both modes
    (``"direct"``).

    Args:
        p: parameters.  Invalid points (no steady state, NaN) give NaN and
            ``valid = False`` without disturbing the rest of a batch.
        initial: initial state (X, Z, Ẋ, Ż) (m, m/s), shape (..., 4); see
            :func:`initial_from_mode` and :func:`initial_from_offset`.
        t_final: end time (s), > 0.
        ts: output times (s), shape (n,), non-decreasing inside [0, t_final] (else
            ValueError, or NaN and ``valid`` False when traced); default ``num_points``
            times evenly spaced from 0 to ``t_final``.
        num_points: number of output times when ``ts`` is not given.
        rtol: relative tolerance of the step-size controller.
        atol: absolute tolerance (m) on the position deviation (velocities: ``atol`` ω
            m/s); default ``rtol`` times the largest initial deviation component.
        solver: ``"tsit5"`` (default), ``"dopri5"`` or ``"dopri8"``.
        max_steps: the solver gives up (``result`` max_steps_reached) after this many.
        stop_on_slack: stop at the time the tether goes slack (l = l0, found by a
            diffrax event); if False, integrate on (Eq. (3) then pushes) and flag slack
            from the output grid only.
        progress: show a tqdm progress bar (diffrax's TqdmProgressMeter).
        adjoint: ``"recursive"`` or ``"direct"`` (see :data:`ADJOINTS`).

    Returns:
        :class:`Solution` in SI units.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()                                    # unstable: the swing grows
        >>> sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), 5 * 5325.0, num_points=201)
        >>> print(bool(sol.successful), tj.result_message(int(sol.result)), sol.states.shape)
        True successful (201, 4)
        >>> print(f"amplitude grew {float(abs(sol.deviation[-1, :2]).max() / abs(sol.deviation[0, :2]).max()):.2f}-fold")
        amplitude grew 2.96-fold
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r}: expected one of {SOLVERS}")
    if adjoint not in ADJOINTS:
        raise ValueError(f"adjoint = {adjoint!r}: expected one of {ADJOINTS}")
    if ts is None and int(num_points) < 2:
        raise ValueError(f"num_points = {num_points!r}: expected at least 2")
    p = p.broadcast()
    y0 = jnp.asarray(initial, dtype=jnp.float64)
    t_final = jnp.asarray(t_final, dtype=jnp.float64)
    if y0.shape[-1:] != (4,):
        raise ValueError(f"initial has shape {y0.shape}; expected (..., 4): X, Z, Ẋ, Ż")
    batch = jnp.broadcast_shapes(p.shape, y0.shape[:-1], t_final.shape)
    if ts is None:
        grid = jnp.linspace(0.0, 1.0, int(num_points)).reshape((1,) * len(batch) + (-1,))
        ts_b = jnp.broadcast_to(t_final, batch)[..., None] * grid
    else:
        ts = jnp.asarray(ts, dtype=jnp.float64)
        if ts.ndim != 1 or ts.shape[0] < 2:
            raise ValueError(f"ts has shape {ts.shape}; expected (n,) with n >= 2")
        _check_grid(ts, t_final)
        ts_b = jnp.broadcast_to(ts, batch + ts.shape)
    n = ts_b.shape[-1]
    flat = Params.tree_unflatten(
        None, [jnp.broadcast_to(v, batch).reshape(-1) for v in p.tree_flatten()[0]]
    )
    out = _simulate_flat(
        flat,
        jnp.broadcast_to(y0, batch + (4,)).reshape(-1, 4),
        jnp.broadcast_to(t_final, batch).reshape(-1),
        ts_b.reshape(-1, n),
        jnp.asarray(rtol, dtype=jnp.float64),
        jnp.asarray(jnp.nan if atol is None else atol, dtype=jnp.float64),
        scalar=batch == (),
        solver=solver,
        max_steps=int(max_steps),
        stop_on_slack=bool(stop_on_slack),
        progress=bool(progress),
        adjoint=adjoint,
    )
    return jax.tree.map(lambda x: x.reshape(batch + x.shape[1:]), out)


@functools.partial(
    jax.jit,
    static_argnames=("scalar", "solver", "max_steps", "stop_on_slack", "progress", "adjoint"),
)
def _simulate_flat(p, y0, t_final, ts, rtol, atol, *, scalar, **options) -> Solution:
    """The compiled kernel of :func:`simulate` on a flat batch (leading axis N)."""
    one = functools.partial(_solve_one, **options)
    if scalar:  # no vmap: keeps diffrax's conds unbatched for a single trajectory
        first = Params.tree_unflatten(None, [v[0] for v in p.tree_flatten()[0]])
        out = one(first, y0[0], t_final[0], ts[0], rtol, atol)
        return jax.tree.map(lambda x: x[None], out)
    return jax.vmap(one, in_axes=(0, 0, 0, 0, None, None))(p, y0, t_final, ts, rtol, atol)


# --------------------------------------------------------------- growth-rate fits


class GrowthFit(NamedTuple):
    """Least-squares fit log a = log a0 + rate t: ``rate`` (1/s), ``log_a0``, the number
    of points used and ``valid`` (at least 3 points and a non-degenerate time span).

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()                                    # unstable: the swing grows
        >>> sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), 5 * 5325.0, num_points=201)
        >>> fit = tj.measure_growth_rate(sol, p)
        >>> print(f"measured {float(fit.rate):.5e} 1/s, linear {float(tj.growth_rate(p)):.5e} 1/s")
        measured 4.14949e-05 1/s, linear 4.14949e-05 1/s
    """

    rate: jax.Array
    log_a0: jax.Array
    count: jax.Array
    valid: jax.Array


@jax.jit
def fit_log_linear(t: jax.Array, a: jax.Array, mask: jax.Array | None = None) -> GrowthFit:
    """Least-squares slope of log a against t over the points where ``mask`` is True
    and a is finite and positive (along the last axis; vmappable, jittable)."""
    use = jnp.isfinite(a) & (a > 0) & jnp.isfinite(t)
    if mask is not None:
        use = use & mask
    weight = use.astype(jnp.float64)
    log_a = jnp.log(jnp.where(use, a, 1.0))
    t0 = jnp.where(use, t, 0.0)
    count = jnp.sum(weight, axis=-1)
    n_safe = jnp.maximum(count, 1.0)
    t_mean = jnp.sum(weight * t0, axis=-1) / n_safe
    y_mean = jnp.sum(weight * log_a, axis=-1) / n_safe
    dt = (t0 - t_mean[..., None]) * weight
    sxx = jnp.sum(dt * dt, axis=-1)
    sxy = jnp.sum(dt * (log_a - y_mean[..., None]), axis=-1)
    ok = (count >= 3) & (sxx > 0)
    rate = jnp.where(ok, sxy / jnp.where(ok, sxx, 1.0), jnp.nan)
    log_a0 = jnp.where(ok, y_mean - rate * t_mean, jnp.nan)
    return GrowthFit(rate, log_a0, count.astype(int), ok)


def position_amplitude(deviation: jax.Array) -> jax.Array:
    """Distance (m) of the subsatellite from its steady position, sqrt(x² + z²)."""
    return jnp.sqrt(deviation[..., 0] ** 2 + deviation[..., 1] ** 2)


def _peaks(t: jax.Array, a: jax.Array):
    """Local maxima of a sampled positive signal, refined by a parabola through the log
    of the three samples around each: (t_peak, a_peak, is_peak), shape of ``a``."""
    y = jnp.log(jnp.where(jnp.isfinite(a) & (a > 0), a, jnp.nan))
    ym, y0, yp = y[..., :-2], y[..., 1:-1], y[..., 2:]
    is_peak = (y0 > ym) & (y0 >= yp)
    curv = ym - 2.0 * y0 + yp
    safe = jnp.where(is_peak & (curv < 0), curv, -1.0)
    delta = jnp.where(is_peak & (curv < 0), 0.5 * (ym - yp) / safe, 0.0)
    h = 0.5 * (t[..., 2:] - t[..., :-2])
    t_peak = t[..., 1:-1] + delta * h
    y_peak = y0 - 0.25 * (ym - yp) * delta
    pad = jnp.zeros(a.shape[:-1] + (1,), dtype=bool)
    padf = jnp.zeros(a.shape[:-1] + (1,))
    return (
        jnp.concatenate([padf, t_peak, padf], axis=-1),
        jnp.exp(jnp.concatenate([padf, jnp.where(is_peak, y_peak, 0.0), padf], axis=-1)),
        jnp.concatenate([pad, is_peak, pad], axis=-1),
    )


@functools.partial(jax.jit, static_argnames=("method",))
def _fit_kernel(ts, amp, deviation, successful, max_amplitude, t_min, *, method):
    if method == "mode":
        t = jnp.broadcast_to(ts, amp.shape)
        is_point = jnp.ones(amp.shape, dtype=bool)
    else:
        t, amp, is_point = _peaks(ts, position_amplitude(deviation))
    window = is_point & (t >= t_min) & (amp <= max_amplitude)
    fit = fit_log_linear(t, amp, window)
    return fit._replace(valid=fit.valid & successful)


def measure_growth_rate(
    sol: Solution,
    p: Params,
    *,
    mode: int | str = "least_stable",
    method: str = "mode",
    max_amplitude: Any = math.inf,
    t_min: Any = 0.0,
) -> GrowthFit:
    """Growth rate (1/s) of the swinging measured from a nonlinear trajectory.

    Methods (both fit log amplitude = log a0 + rate t by least squares, over the samples
    with t >= ``t_min`` and amplitude <= ``max_amplitude``, the small-amplitude part):

    - ``"mode"`` (default): the amplitude of the chosen linear mode in the deviation,
      :func:`mode_amplitude`, at every output time.  The projection removes the other
      modes and the oscillation, so a few periods suffice, even for the slowly damped
      modes (Re s ~ -6e-7 1/s at λ = 2e-5).
    - ``"peaks"``: model-free; the local maxima of the distance sqrt(x² + z²) from the
      steady position (a pure mode's ellipse peaks twice a period at equal phase, so the
      peaks grow as exp(Re s t)), refined by a parabola in log.  Needs one dominant mode
      and an output grid that resolves its period.

    Args:
        sol: from :func:`simulate` (batch shape ``S``).
        p: the parameters of the run, broadcasting to ``S``.
        mode: the mode for ``"mode"`` (see :func:`initial_from_mode`).
        method: ``"mode"`` or ``"peaks"``.
        max_amplitude: upper limit (m) of the amplitudes used in the fit.
        t_min: start (s) of the fit window.

    Returns:
        :class:`GrowthFit` ``(rate, log_a0, count, valid)``, of the batch shape of
            ``sol``.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()                                    # unstable: the swing grows
        >>> sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), 5 * 5325.0, num_points=201)
        >>> fit = tj.measure_growth_rate(sol, p)
        >>> print(f"measured {float(fit.rate):.5e} 1/s, linear {float(tj.growth_rate(p)):.5e} 1/s")
        measured 4.14949e-05 1/s, linear 4.14949e-05 1/s
    """
    if method not in ("mode", "peaks"):
        raise ValueError(f"method = {method!r}: expected 'mode' or 'peaks'")
    if method == "mode":
        amp = mode_amplitude(p, sol.deviation, mode)
    else:
        amp = jnp.zeros(sol.deviation.shape[:-1])  # unused: the peaks come from x, z
    return _fit_kernel(
        sol.ts, amp, sol.deviation, sol.successful,
        jnp.asarray(max_amplitude, dtype=jnp.float64), jnp.asarray(t_min, dtype=jnp.float64),
        method=method,
    )


class GrowthComparison(NamedTuple):
    """Linear against nonlinear growth rate of the least stable mode, per point:
    ``linear`` Re s and ``nonlinear`` (measured) rates (1/s), their
    ``relative_difference``, the mode's angular ``frequency`` |Im s| (rad/s), the
    duration ``t_final`` (s) of the run, and ``valid``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> cmp = tj.compare_growth_rates(tj.Params.paper(), num_points=201)
        >>> print(f"linear {float(cmp.linear):.5e}, nonlinear {float(cmp.nonlinear):.5e} 1/s")
        linear 4.14949e-05, nonlinear 4.14949e-05 1/s
    """

    linear: jax.Array
    nonlinear: jax.Array
    relative_difference: jax.Array
    frequency: jax.Array
    t_final: jax.Array
    valid: jax.Array


def compare_growth_rates(
    p: Params,
    *,
    amplitude: Any = 0.1,
    t_final: Any = None,
    periods: Any = 8.0,
    num_points: int = 401,
    rtol: Any = 1e-10,
    method: str = "mode",
) -> GrowthComparison:
    """For each parameter point, the linear growth rate of the least stable mode
    (:func:`tetherjax.least_stable_mode`, from the same spectrum) beside the rate measured
    in the nonlinear simulation started on that mode with ``amplitude`` (m).

    The run lasts ``t_final`` (s), by default ``periods`` periods 2π/ω_j of the mode.
    At the default 0.1 m the motion is deep in the linear regime (the Note's unstable
    case leaves it at ~2.5e4 m) and the measured rates match the linear ones to ~1e-6
    relative, even for the slowly damped slow mode at λ = 2e-5, whose amplitude falls by
    only ~1.5 % over the run: the mode projection needs no visible decay.  (Not jitted as
    a whole, so that its simulation shares the compiled kernel of :func:`simulate`.)


    Args:
        p: parameters; every point is one run.
        amplitude: initial semi-major axis on the least stable mode (m).
        t_final: duration of each run (s); default ``periods`` periods of the mode.
        periods: the default duration, in periods 2π/ω_j of the mode.
        num_points: output samples per run.
        rtol: relative tolerance of the integration.
        method: how the nonlinear rate is measured, as in :func:`measure_growth_rate`.

    Returns:
        :class:`GrowthComparison`; ``relative_difference`` = (nonlinear - linear) /
        |linear|.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> cmp = tj.compare_growth_rates(tj.Params.paper(), num_points=201)
        >>> print(f"linear {float(cmp.linear):.5e}, nonlinear {float(cmp.nonlinear):.5e} 1/s")
        linear 4.14949e-05, nonlinear 4.14949e-05 1/s
    """
    p = broadcast_params(p)
    value, _ = _chosen(modal_basis(p, "least_stable"))
    linear = jnp.real(value)
    frequency = jnp.abs(jnp.imag(value))
    if t_final is None:
        t_final = periods * 2.0 * jnp.pi / frequency
    t_final = jnp.broadcast_to(jnp.asarray(t_final, dtype=jnp.float64), p.shape)
    y0 = initial_from_mode(p, "least_stable", amplitude)
    sol = simulate(p, y0, t_final, num_points=num_points, rtol=rtol)
    fit = measure_growth_rate(sol, p, method=method)
    rel = (fit.rate - linear) / jnp.abs(linear)
    valid = fit.valid & jnp.isfinite(rel)
    return GrowthComparison(linear, fit.rate, rel, frequency, t_final, valid)


# ------------------------------------------------------------ checks and departure


@jax.jit
def jacobi_change(p: Params, deviation: jax.Array) -> jax.Array:
    """Change of the Jacobi-like integral from its steady-state value (J/kg),

        E = ½ (Ẋ² + Ż²) - (3/2) ω² X² + ½ (EA/m) (l - l0)² / l0,

    conserved by Eqs. (1)-(5) when there is no drag (ρ_s C_D S/m = 0): multiplying
    Eq. (1) by Ẋ and Eq. (2) by Ż and adding gives dE/dt = -(D/m)(Ẋ²/v + Ż).  Written
    in the deviation (x, z, ẋ, ż) without cancellation,

        ΔE = ½ (ẋ² + ż²) - (3/2) ω² (2 X_s + x) x + ½ (EA/m)/l0 δl (δl + 2 (l_s - l0)),
        δl = l - l_s = (2 X_s x + x² + 2 Z_s z + z²) / (l + l_s).

    Args:
        p: parameters, broadcasting with ``deviation.shape[:-2]``.
        deviation: (x, z, ẋ, ż) (m, m/s) at n times, shape ``S + (n, 4)``.

    Returns:
        ΔE (J/kg = m²/s²), shape ``S + (n,)``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> p = tj.Params.paper(rho_cds_m=0.0)                      # no drag: the integral is conserved
        >>> print(tj.jacobi_change(p, jnp.array([[1.0, 0.0, 0.0, 0.0]])).round(6))   # J/kg, shape (n,)
        [9.8e-05]
    """
    p = broadcast_params(p, deviation.shape[:-2])
    eq = equilibrium(p)
    x, z, xd, zd = (deviation[..., i] for i in range(4))
    xs, zs, ls, strain, w, ea_m, l0 = (
        v[..., None] for v in (eq.X, eq.Z, eq.l, eq.strain, p.omega, p.ea_m, p.l0)
    )
    length = jnp.sqrt((xs + x) ** 2 + (zs + z) ** 2)
    dl = (2.0 * xs * x + x * x + 2.0 * zs * z + z * z) / (length + ls)
    return (
        0.5 * (xd * xd + zd * zd)
        - 1.5 * w**2 * (2.0 * xs + x) * x
        + 0.5 * ea_m / l0 * dl * (dl + 2.0 * l0 * strain)
    )


@jax.jit
def tolerance_check(sol: Solution, tight: Solution) -> jax.Array:
    """Integration-error estimate: the largest position difference between a run and a
    rerun at tighter tolerances, relative to the largest position deviation, over the
    output times both have (shape: the batch shape).

    Args:
        sol: a run from :func:`simulate`.
        tight: the same run at tighter tolerances (e.g. ``rtol`` / 100).

    Returns:
        The relative difference (dimensionless), of the batch shape.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> x0 = tj.initial_from_mode(p)
        >>> sol = tj.simulate(p, x0, 5 * 5325.0, num_points=201)
        >>> tight = tj.simulate(p, x0, 5 * 5325.0, num_points=201, rtol=1e-11)
        >>> print(float(tj.tolerance_check(sol, tight)) < 1e-6)
        True
    """
    both = jnp.isfinite(sol.deviation[..., 0]) & jnp.isfinite(tight.deviation[..., 0])
    diff = position_amplitude(sol.deviation - tight.deviation)
    size = position_amplitude(tight.deviation)
    big = jnp.max(jnp.where(both, size, 0.0), axis=-1)
    return jnp.max(jnp.where(both, diff, 0.0), axis=-1) / big


class Departure(NamedTuple):
    """Where the nonlinear growth leaves the linear one (one trajectory; Python floats,
    NaN where it never does within the run).

    Attributes:
        t_rate, amplitude_rate: first time (s) and mode amplitude (m) at which the local
            growth rate differs from the linear one by more than ``tolerance`` (relative;
            NaN for a neutral mode, Re s = 0); the
            local rate is the change, over one period of the mode, of the mean of
            log amplitude over a period (centred on the sample).
        t_ratio, amplitude_ratio: first time and amplitude at which the (period-averaged)
            amplitude differs from the linear prediction a0 exp(Re s t) by more than
            ``tolerance``.
        linear_rate: Re s of the mode (1/s).
        local_rate: the local growth rate at every output time (1/s), NumPy array.
        amplitude: the mode amplitude at every output time (m), NumPy array.
        smoothed: its geometric mean over one period centred on each time (m; NaN
            within half a period of the ends); the amplitudes reported above are these.
        predicted: the linear prediction at every output time (m), NumPy array.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), 5 * 5325.0, num_points=201)
        >>> d = tj.linear_departure(sol, p)                          # 5 orbits: still linear
        >>> print(d.t_rate, f"{d.linear_rate:.4e}")
        nan 4.1495e-05
    """

    t_rate: float
    amplitude_rate: float
    t_ratio: float
    amplitude_ratio: float
    linear_rate: float
    local_rate: np.ndarray
    amplitude: np.ndarray
    smoothed: np.ndarray
    predicted: np.ndarray


def linear_departure(
    sol: Solution, p: Params, *, mode: int | str = "least_stable", tolerance: float = 0.1
) -> Departure:
    """Locate where a single nonlinear run departs from the linear theory of ``mode``.

    The run should start on that mode (:func:`initial_from_mode`), on a uniform output
    grid that resolves the mode's period.  The local rate averages over one period of
    the mode so that the harmonics the nonlinearity adds drop out; the first and last
    period have no full window and are NaN.

    Args:
        sol: one run from :func:`simulate` (no batch axes), started on ``mode``.
        p: its parameters (scalar).
        mode: the linear mode it started on, as in :func:`initial_from_mode`.
        tolerance: relative departure of the local rate (and of the amplitude from the
            linear prediction) that counts as leaving the linear theory (0.1: 10 %).

    Returns:
        :class:`Departure` (Python floats; NaN where the run stays linear, as in a
            short run).

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), 5 * 5325.0, num_points=201)
        >>> d = tj.linear_departure(sol, p)                          # 5 orbits: still linear
        >>> print(d.t_rate, f"{d.linear_rate:.4e}")
        nan 4.1495e-05
    """
    if sol.ts.ndim != 1:
        raise ValueError("linear_departure takes a single trajectory (no batch axes)")
    if p.shape != ():
        raise ValueError("linear_departure takes scalar parameters")
    value, _ = _chosen(modal_basis(p, mode))
    s = complex(value)
    rate = float(s.real)
    period = 2.0 * np.pi / abs(s.imag)
    t = np.asarray(sol.ts)
    amp = np.asarray(mode_amplitude(p, sol.deviation, mode))
    dt = t[1] - t[0]
    k = max(1, int(round(period / dt)))  # samples per period
    log_a = np.log(np.where(np.isfinite(amp) & (amp > 0), amp, np.nan))
    # Mean of log a over one period ending at each sample (a boxcar over a period kills
    # the oscillation at the mode's frequency and its harmonics, which a least-squares
    # slope over one period would not); the rate is the change of that mean over one
    # period, centred: exact for a pure exponential.
    csum = np.concatenate([[0.0], np.cumsum(log_a)])
    mean = np.full(t.shape, np.nan)
    mean[k - 1 :] = (csum[k:] - csum[:-k]) / k  # mean over samples i-k+1 .. i
    local = np.full(t.shape, np.nan)
    idx = np.arange(len(t))
    ahead = idx + k - 1  # the window [i, i + k - 1] ends here
    behind = idx - 1  # the window [i - k, i - 1] ends here
    ok = (behind >= k - 1) & (ahead < len(t))
    local[ok] = (mean[ahead[ok]] - mean[behind[ok]]) / (k * dt)
    centred = idx - k // 2 + k - 1
    inside = (centred >= k - 1) & (centred < len(t))
    smooth = np.full(t.shape, np.nan)
    smooth[inside] = np.exp(mean[centred[inside]])
    predicted = amp[0] * np.exp(rate * (t - t[0]))

    def first(bad):
        hits = np.flatnonzero(bad)
        return (float(t[hits[0]]), float(smooth[hits[0]])) if hits.size else (np.nan, np.nan)

    with np.errstate(invalid="ignore"):
        # A neutral mode (Re s = 0, e.g. without drag) has no relative rate to leave.
        t_rate, a_rate = first(np.abs(local - rate) > tolerance * abs(rate)) if rate else (
            np.nan, np.nan)
        t_ratio, a_ratio = first(np.abs(smooth / predicted - 1.0) > tolerance)
    return Departure(t_rate, a_rate, t_ratio, a_ratio, rate, local, amp, smooth, predicted)
