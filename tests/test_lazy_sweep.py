"""Lazy sweeps (issue 24.2): ``tj.sweep(..., lazy=True)`` is a Dataset backed by dask
arrays, one task per block, whose values equal the eager sweep's bit for bit; asking
for a slice runs only the blocks that hold it; ``to_zarr`` writes it."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import tetherjax as tj

dask = pytest.importorskip("dask")

AXES = {
    "lam": np.geomspace(1e-7, 1e-3, 29),
    "ea_m": np.geomspace(0.3, 200.0, 17),
    "rho_cds_m": np.array([1e-11, 4e-9, 2e-8]),
}


def _same(a: xr.Dataset, b: xr.Dataset) -> None:
    assert list(a.data_vars) == list(b.data_vars)
    for q in a.data_vars:
        assert a[q].dims == b[q].dims, q
        x, y = a[q].values, b[q].values
        assert x.dtype == y.dtype, q
        assert np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"), q
    assert a.attrs == b.attrs or set(b.attrs) - set(a.attrs) == {"tetherjax_lazy_blocks"}


@pytest.mark.parametrize("axes", [
    AXES,
    {"ea_m": AXES["ea_m"], "rho_cds_m": AXES["rho_cds_m"]},  # no λ axis
    {"lam": AXES["lam"]},  # λ alone: the λ-free variables are scalars
], ids=["lam-ea-rho", "no-lam", "lam-only"])
def test_lazy_values_equal_the_eager_sweep_bit_for_bit(axes):
    eager = tj.sweep(axes, quiet=True)
    lazy = tj.sweep(axes, quiet=True, lazy=True, chunk_size=10)
    assert all(isinstance(lazy[q].data, dask.array.Array) for q in lazy.data_vars)
    assert max(lazy.growth_rate.data.numblocks) > 1
    with dask.config.set(scheduler="threads"):
        _same(eager, lazy.compute())
    assert dict(lazy.sizes) == dict(eager.sizes)


def test_a_selection_runs_only_its_blocks(monkeypatch):
    from tetherjax._sweep.store import _BlockComputer

    seen = []
    dispatch = _BlockComputer.dispatch
    monkeypatch.setattr(_BlockComputer, "dispatch",
                        lambda self, step: seen.extend(step) or dispatch(self, step))
    lazy = tj.sweep(AXES, quiet=True, lazy=True, chunk_size=100)
    n_blocks = int(np.prod(lazy.growth_rate.data.numblocks))
    with dask.config.set(scheduler="sync"):
        value = lazy.growth_rate.isel(lam=3, ea_m=2, rho_cds_m=1).compute()
    assert len(seen) == 1 < n_blocks
    eager = tj.sweep(AXES, quantities=["growth_rate"], quiet=True)
    assert float(value) == float(eager.growth_rate.isel(lam=3, ea_m=2, rho_cds_m=1))


def test_lazy_to_zarr_writes_the_eager_values(tmp_path):
    lazy = tj.sweep(AXES, quantities=["stable", "growth_rate", "lambda_crit"], quiet=True,
                    lazy=True, chunk_size=200)
    lazy.to_zarr(tmp_path / "l.zarr")
    back = xr.open_zarr(tmp_path / "l.zarr").load()
    eager = tj.sweep(AXES, quantities=["stable", "growth_rate", "lambda_crit"], quiet=True)
    for q in eager.data_vars:
        assert np.array_equal(back[q].values, eager[q].values, equal_nan=True), q


def test_lazy_refuses_store_and_devices(tmp_path):
    with pytest.raises(ValueError, match="exclude each other"):
        tj.sweep(AXES, lazy=True, store=tmp_path / "s.zarr")
    with pytest.raises(ValueError, match="devices= does not apply"):
        tj.sweep(AXES, lazy=True, devices=1)


def test_a_lazy_model_sweep_equals_the_eager_one_bit_for_bit():
    from tetherjax.models import note

    axes = {"lam": np.geomspace(1e-6, 1e-3, 23), "ea_m": np.geomspace(1.0, 1e3, 17)}
    kw = dict(quantities=["stable", "hopf"], model=note, chunk_size=64, quiet=True)
    eager = tj.sweep(axes, **kw)
    lazy = tj.sweep(axes, lazy=True, **kw)
    assert max(lazy.stable.data.numblocks) > 1
    with dask.config.set(scheduler="threads"):
        _same(eager, lazy.compute())
