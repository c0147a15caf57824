"""Parameter sweeps: the stability kernels over N-D grids, evaluated in bounded chunks.

Data flow.  A sweep is given 1-D axes (one per swept :class:`Params` field, in
dimension order) and scalar values for the other fields.  No N-D copy of the inputs is
ever built on the host: the grid is cut into tiles of fixed shape, a chunk of tiles at
a time goes through one jitted kernel that turns tile indices into per-axis indices,
gathers the parameter values from the 1-D axes and runs the core kernels on them, and
each chunk's results are copied into preallocated host arrays, which become the
:class:`xarray.Dataset`.  The working memory is that of one chunk, whatever the grid
size, and the results do not depend on the chunk size, bit for bit (see
:class:`_Tiling` for what that takes on XLA's CPU backend).

λ is special.  It enters the characteristic polynomial linearly (see
:mod:`tetherjax._stability.routh_hurwitz`), so the λ-free parts of the Routh-Hurwitz test
(:func:`lambda_form`) are computed once per point of the *other* axes and the test
itself (:func:`stable_in_lambda`) is a cheap broadcast over the λ axis.  The grid is
therefore laid out internally as (points of the other axes, λ); the λ-free results
(the steady state, λ* and its Eq. (21) approximation) are computed once per point of
the other axes and stored without a λ dimension.
"""


from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .grid import (  # noqa: F401  (re-exported: the sweep's public catalogue)
    DEFAULT_CHUNK_SIZE,
    DEFAULT_CHUNK_SIZE_NO_SPECTRUM,
    LAMBDA_FREE,
    QUANTITIES,
    QUANTITY_META,
    _check_axes,
    _check_chunk_size,
    _check_fixed,
    _check_inputs,
    _check_quantities,
    _plan,
    _Plan,
    infer_spacing,
)
from .tiles import _copy_out, _dataset, _host_arrays, _Kernel, _progress

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

# --------------------------------------------------------------------------- driver


def sweep(
    axes: Mapping[str, Any],
    fixed: Mapping[str, float] | None = None,
    quantities: Iterable[str] | str | None = None,
    *,
    quiet: bool = False,
    chunk_size: int | None = None,
    spacing: Mapping[str, str] | None = None,
    attrs: Mapping[str, Any] | None = None,
    devices: int | Sequence[Any] | None = None,
    store: str | os.PathLike[str] | None = None,
    inputs: Any = None,
    model: Any = None,
    client: Any = None,
    lazy: bool = False,
) -> "xr.Dataset":
    """Evaluate the stability kernels over the grid spanned by 1-D parameter axes.

    Args:
        axes: ``{field: 1-D array}`` for the swept :class:`Params` fields, in dimension
            order (e.g. ``{"lam": np.geomspace(1e-6, 1e-3, 300), "ea_m": [5, 10, 20]}``);
            values in the field's unit (:data:`tetherjax.UNITS`), finite.
        fixed: values of other fields; fields in neither take the Note's values
            (:data:`tetherjax._model.params.PAPER`).  Each must be inside its own range.
        quantities: data variables to compute, a subset of :data:`QUANTITIES`
            (default: all); ``valid`` is always included.
        quiet: no progress bar (otherwise one appears on sweeps longer than a second).
        chunk_size: points per block (default 2^18 with the spectrum, 2^23 without);
            bounds the working memory; the results do not depend on it, bit for bit.
        spacing: ``{field: "log" | "linear"}``, how each axis is best drawn (stored as
            the coordinate's ``spacing`` attribute; inferred where not given).
        attrs: extra global attributes (strings or numbers) for the Dataset.
        devices: the local JAX devices to spread the chunks over: None for all of
            ``jax.local_devices()`` (several GPUs, or CPU devices forced with
            ``XLA_FLAGS=--xla_force_host_platform_device_count=N``), an integer n
            for the first n, or a sequence of devices.  The results do not depend
            on it, bit for bit.
        store: a folder ``PATH.zarr``: write the results there block by block
            (a chunked Zarr store, :mod:`tetherjax._sweep.store`) instead of holding them
            in memory, resume from the blocks a killed run already finished, and
            return the store opened lazily with :func:`xarray.open_zarr`.  In a
            multi-host run (``jax.distributed``) every process computes its share
            of the blocks into the same store.
        inputs: an input map for physical axes, e.g.
            ``tetherjax.SystemInputs(tetherjax.MSISAtmosphere.from_preset("solar-max"))``:
            the axes and ``fixed`` are then System and atmosphere inputs
            (:class:`tetherjax._physics.inputs.SystemInputs`), turned into the Note's
            groups inside the jitted tiles; the operating point's quantities
            (``sub_altitude``, ``lam``, ``rho_cds_m``, ``margin``, ...) are added.
        model: a :class:`tetherjax.Model` (e.g. ``tetherjax.models.reel``): sweep its
            parameters through the generic engine instead (``valid``, ``stable``,
            ``growth_rate``, ``hopf``; :mod:`tetherjax._sweep.model_sweep`), block by
            block; with ``store`` into a resumable store, with ``client`` on a Dask
            cluster (the same bits in memory, in a store and on a cluster).
        client: with ``store``, compute the store's blocks on a Dask cluster, one task
            per block (:mod:`tetherjax._sweep.cluster`): a ``dask.distributed.Client``,
            a scheduler's address (``"tcp://HOST:PORT"``) or ``"local:N"`` (N worker
            processes started on this machine for this sweep).  The store is the same,
            bit for bit, as without a cluster; lost workers' blocks are redone.  Needs
            ``pip install 'tetherjax[cluster]'``.
        lazy: return at once a Dataset backed by dask arrays, one task per block of
            about ``chunk_size`` points (:mod:`tetherjax._sweep.lazy`): a value is
            computed when asked (``.compute()``, ``.values``, ``.to_zarr``), on the
            active Dask scheduler, with the same bits as an eager sweep.  Needs dask.

    Returns:
        :class:`xarray.Dataset` with one dimension per axis (coordinates carry
        ``units``, ``long_name`` and ``spacing``) and the data variables

        - ``growth_rate`` (1/s), ``frequency`` (rad/s): the least stable mode
            (:func:`least_stable_mode`), NaN where ``valid`` is False;
        - ``stable`` (bool): exact Routh-Hurwitz stability (:func:`is_stable`; over a λ
            axis computed as ``stable_in_lambda(lambda_form(p), λ)``, bit-identical);
        - ``valid`` (bool): a steady state exists and the inputs are physical;
        - ``lambda_crit`` (exact λ*), ``lambda_crit_approx`` (Eq. (21)) (1/m), and the
            steady state ``X``, ``Z``, ``l`` (m), ``tension_m`` (N/kg), ``strain``:
            these do not depend on λ, so over a λ axis they lack the λ dimension (xarray
            broadcasts them where needed) and are evaluated at the steady state, which
            exists independently of λ.

        Global attributes record the fixed parameters (``fixed_<field>``, and
        ``fixed_parameters`` as text), the swept fields and the tetherjax version.

    Raises:
        ValueError: an axis or fixed value outside its field's range, an unknown field
            or quantity (one line naming it).
        StoreMismatchError: ``store`` holds another sweep's results.

    Examples:
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> ds = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4), "ea_m": np.array([5.0, 20.0, 200.0])},
        ...               quantities=["stable", "growth_rate"], quiet=True)
        >>> dict(ds.sizes)
        {'lam': 4, 'ea_m': 3}
        >>> print(ds.stable.values)
        [[ True  True  True]
         [False  True  True]
         [False False  True]
         [False False False]]
    """
    if client is not None:
        from .._cluster.client import check_client

        check_client(client)
        if store is None:
            raise ValueError("client= needs store=PATH.zarr on a file system every worker "
                             "shares: each block task writes its results there")
        if lazy:
            raise ValueError("lazy=True computes on the active Dask scheduler when a value is "
                             "asked for; client= is for store sweeps: give one of them")
    if lazy and store is not None:
        raise ValueError("lazy=True and store= exclude each other: a store sweep already "
                         "returns the store opened lazily (backed by dask arrays)")
    if model is not None:
        # A user's model (tetherjax.Model): its own block kernel, through the same
        # blocks, stores and clusters (tetherjax._sweep.model_sweep).
        return _model_sweep(model, axes, fixed, quantities, quiet, chunk_size, spacing, attrs,
                            devices, store, inputs, client, lazy)
    axes, fixed_values, wanted, bound = _check_inputs(axes, fixed, quantities, inputs)
    if bound is not None:
        import json

        attrs = {"inputs": json.dumps(bound.describe, sort_keys=True), **dict(attrs or {})}
    chunk = _check_chunk_size(chunk_size, wanted)
    spacing = dict(spacing or {})
    for n, value in spacing.items():
        if n not in axes or value not in ("log", "linear"):
            raise ValueError(
                f"spacing must map swept axes to 'log' or 'linear', got {n!r}: {value!r}"
            )

    if store is not None:
        from .store import sweep_to_store

        return sweep_to_store(
            store, axes, fixed_values, wanted, chunk, spacing, attrs, quiet, devices, bound,
            _cluster_runner(client),
        )
    from .sharding import process_info

    if process_info()[1] > 1:
        raise ValueError(
            "a multi-host sweep (jax.process_count() > 1) needs store=PATH.zarr on a "
            "file system all hosts share: each process writes its own blocks there"
        )
    if lazy:
        from .lazy import lazy_sweep

        return lazy_sweep(axes, fixed_values, wanted, chunk, spacing, attrs, devices, bound)
    plan = _plan(axes, wanted, chunk, bound)
    aux = None if bound is None else bound.aux
    full_out, outer_out = _evaluate(plan, axes, fixed_values, quiet, devices, aux)
    return _dataset(plan, axes, fixed_values, spacing, attrs, full_out, outer_out)



def _model_sweep(model, axes, fixed, quantities, quiet, chunk_size, spacing, attrs, devices,
                 store, inputs, client, lazy):
    from .model_sweep import ModelEngine, check_model_sweep, model_sweep

    if inputs is not None:
        raise ValueError("inputs= (physical axes) does not apply to model=: a model's axes "
                         "are its own parameters")
    if store is None and not lazy:
        return model_sweep(model, axes, fixed, quantities, quiet=quiet, chunk_size=chunk_size,
                           spacing=spacing, attrs=attrs, devices=devices)
    axes, fixed_values, wanted, chunk = check_model_sweep(model, axes, fixed, quantities, chunk_size)
    if lazy:
        from .lazy import lazy_sweep

        return lazy_sweep(axes, fixed_values, wanted, chunk, dict(spacing or {}), attrs, devices,
                          None, ModelEngine(model))
    from .store import sweep_to_store

    return sweep_to_store(store, axes, fixed_values, wanted, chunk, dict(spacing or {}), attrs,
                          quiet, devices, None, _cluster_runner(client), ModelEngine(model))


def _cluster_runner(client):
    """What computes a store's blocks on a Dask cluster (None without a client: the
    store sweeps them in this process; store.py knows nothing of Dask)."""
    if client is None:
        return None
    import functools

    from .cluster import run_blocks

    return functools.partial(run_blocks, client)


def _evaluate(
    plan: _Plan,
    axes: dict[str, np.ndarray],
    fixed: dict[str, float],
    quiet: bool,
    devices: tuple[Any, ...] | None = None,
    aux: Any = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Run the chunks and fill the host arrays: (points of the other axes, λ) for
    the per-point quantities, (points of the other axes,) for the λ-free ones.
    With D devices, D consecutive chunks go out per step, one per device."""
    from .sharding import resolve_devices

    devices = resolve_devices(devices)
    kernel = _Kernel(plan, fixed, devices, aux)
    full_out, outer_out = _host_arrays(plan)
    lam_axis = axes["lam"] if plan.lam_swept else np.array([fixed.get("lam", 0.0)])
    placed = kernel.place([(tuple(axes[n] for n in plan.other), lam_axis)])

    tiling = plan.tiling
    chunk_starts = list(range(0, tiling.n_tiles, tiling.m))
    steps = [chunk_starts[i : i + kernel.n] for i in range(0, len(chunk_starts), kernel.n)]

    def dispatch(firsts: list[int]):
        # A short last step repeats its last chunk on the idle devices (dropped).
        return firsts, kernel.run(firsts + firsts[-1:] * (kernel.n - len(firsts)), placed)

    def store(firsts: list[int], result) -> int:
        host = kernel.fetch(result)
        return sum(_copy_out(plan, full_out, outer_out, f, *h) for f, h in zip(firsts, host))

    with _progress(plan.n_outer * plan.n_lam, quiet, kernel.n) as bar:
        pending = dispatch(steps[0])  # compiles (or loads) the kernel: the bar says so
        # One step in flight while the previous one is copied out (JAX dispatches
        # asynchronously), so the host copy overlaps the next step's computation.
        for firsts in steps[1:]:
            following = dispatch(firsts)
            bar.update(store(*pending))
            pending = following
        bar.update(store(*pending))
    return full_out, outer_out


