"""Lazy sweeps (``tj.sweep(..., lazy=True)``): a Dataset backed by dask arrays, one
task per block of the grid, computed only when a value is asked for.

The grid is cut into the blocks a store sweep would use (:func:`store.block_shape`
of ``chunk_size``); block ``i`` is one Dask task that computes every quantity of the
block with the store sweep's kernel (:class:`tetherjax._sweep.store._BlockComputer`,
compiled once per process), and each data variable is the blocks' pieces put
together with :func:`dask.array.block`.  So ``ds.growth_rate.sel(lam=..., method=
"nearest").compute()`` runs only the blocks that hold the selection, on whatever
Dask scheduler is active (the threaded one, or a ``distributed.Client``'s cluster),
and ``ds.to_zarr(PATH)`` writes block by block; the values are those of an eager
sweep, bit for bit (the same program per block).  λ-free variables (no λ dimension)
come from the blocks at the first λ position.  A task's key names the sweep's
fingerprint and the block, so that the same block asked twice in one graph is
computed once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr


def _import_dask():
    try:
        import dask
        import dask.array
    except ImportError:
        from .._cluster.client import DaskMissing

        raise DaskMissing("lazy=True needs dask: pip install 'tetherjax[cluster]' "
                          "(or pip install dask)") from None
    return dask


def _block(job, index: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Compute block ``index`` of ``job`` (a :class:`~tetherjax._sweep.store.BlockJob`):
    ``(full, outer)`` host arrays cut to its extent."""
    from .store import BLOCK_LOCK, _block_data, block_computer

    with BLOCK_LOCK:
        computer = block_computer(job)
        [(_, full_out, outer_out)] = computer.host(*computer.dispatch([index]))
    return _block_data(computer.blocks, computer.plan, index, full_out, outer_out)


def lazy_sweep(axes, fixed, wanted, chunk, spacing, attrs, devices, inputs, engine=None) -> "xr.Dataset":
    """The body of ``tetherjax.sweep(..., lazy=True)`` (checked arguments); ``engine``:
    a model's (:class:`tetherjax._sweep.model_sweep.ModelEngine`), else the Note's."""
    dask = _import_dask()
    import dask.array as da

    from .grid import _plan
    from .store import BlockJob, _Blocks, _spec, block_shape, fingerprint
    from .tiles import _dataset, _host_arrays, _var_attrs

    if devices is not None:
        raise ValueError("devices= does not apply to lazy=True: each block task runs on one "
                         "device; a Dask cluster spreads the tasks")
    names = tuple(axes)
    sizes = tuple(a.size for a in axes.values())
    blocks = _Blocks(names, sizes, block_shape(sizes, chunk))
    fp = fingerprint(_spec(axes, fixed, wanted, inputs, engine))
    job = BlockJob(names, sizes, blocks.block, dict(axes), dict(fixed), frozenset(wanted),
                   inputs, fp, engine=engine)
    if engine is None:
        plan = _plan(axes, wanted, chunk, inputs)
        block_plan = _plan({n: np.empty(b) for n, b in zip(names, blocks.block)}, wanted, 1 << 62, inputs)
        full_host, outer_host = _host_arrays(block_plan)  # the dtypes, from the arrays themselves
        dtypes = {q: a.dtype for q, a in {**full_host, **outer_host}.items()}
        del full_host, outer_host
        template = _dataset(plan, axes, fixed, spacing, attrs, {}, {})
    else:
        plan = engine.plan(names, wanted)
        dtypes = plan.dtypes
        template = engine.dataset(plan, axes, fixed, spacing, attrs, {})

    token = f"tetherjax-sweep-{fp[:16]}"
    job_key = dask.delayed(job, pure=True)
    tasks = [dask.delayed(_block, pure=True)(job_key, i, dask_key_name=f"{token}-{i}")
             for i in range(blocks.n)]
    counts = blocks.counts
    lam = names.index("lam") if "lam" in names else None

    def shape_of(index: int, drop_lam: bool) -> tuple[int, ...]:
        region = blocks.region(index)
        return tuple(s.stop - s.start for d, s in enumerate(region) if not (drop_lam and d == lam))

    def assembled(q: str, outer: bool):
        def nest(prefix: tuple[int, ...]):
            d = len(prefix)
            if d == len(counts):
                index = int(np.ravel_multi_index(prefix, counts))
                piece = tasks[index][1 if outer else 0][q]
                return da.from_delayed(piece, shape=shape_of(index, outer), dtype=dtypes[q],
                                       name=f"{token}-{q}-{index}")
            if outer and d == lam:
                return nest(prefix + (0,))  # λ-free: the first λ position only
            return [nest(prefix + (j,)) for j in range(counts[d])]

        return da.block(nest(()))

    other = tuple(n for n in names if n != "lam")
    for q in plan.meta:
        if q in plan.full_names:
            template[q] = (names, assembled(q, False), _var_attrs(plan, q))
        elif q in plan.outer_names:
            template[q] = (other, assembled(q, True), _var_attrs(plan, q))
    template.attrs["tetherjax_lazy_blocks"] = list(blocks.block)
    return template
