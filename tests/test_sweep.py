"""The sweep engine: grids against point-by-point evaluation of the core kernels,
chunk-size invariance (bit for bit), the λ-interval shortcut against elementwise
``is_stable``, the Dataset's labels, and bounded host memory."""

import subprocess
import sys
import tracemalloc

import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import tetherjax as tj
import tetherjax._sweep.grid as sweep_module
from tetherjax._sweep.engine import LAMBDA_FREE, QUANTITIES

# A small 3-D grid that reaches every corner: EA/m below 3 ω² l0 = 0.418 N/kg and
# ρ_s C_D S/m above the |Z_s| < l_s limit (no steady state), a negative λ (invalid
# input), and λ on both sides of λ*.
LAM = np.concatenate([[-1e-5], np.geomspace(1e-7, 1e-3, 69)])
EA = np.geomspace(0.3, 200.0, 13)
RHO = np.geomspace(1e-11, 2e-8, 6)
AXES = {"ea_m": EA, "lam": LAM, "rho_cds_m": RHO}  # λ in the middle: the hardest layout


@pytest.fixture(scope="module", autouse=True)
def small_tiles():
    """Tiles of 64 × 64 points (λ segments of 64), so that this small grid spans
    2 × 2 tiles and the chunk size changes how many tiles a chunk holds."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sweep_module, "TILE_POINTS", 64 * 64)
        mp.setattr(sweep_module, "MAX_LAM_TILE", 64)
        yield


@pytest.fixture(scope="module")
def grid(small_tiles):
    tiling = sweep_module._tiling(EA.size * RHO.size, LAM.size, 10**9)
    assert (tiling.n_tk, tiling.n_tl, tiling.m) == (2, 2, 4)
    return tj.sweep(AXES, quiet=True, chunk_size=10**9)


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def assert_bit_identical(a: xr.Dataset, b: xr.Dataset) -> None:
    xr.testing.assert_identical(a, b)
    for name in a.data_vars:
        assert a[name].dtype == b[name].dtype, name
        assert bits(a[name].values) == bits(b[name].values), name


def pointwise(axes: dict, fixed: dict, index: np.ndarray) -> tj.Params:
    """Params at the grid points ``index`` (n, ndim), built without the sweep."""
    values = {name: np.asarray(axis)[index[:, d]] for d, (name, axis) in enumerate(axes.items())}
    return tj.Params.paper(**fixed, **values)


def random_points(shape, n, seed):
    rng = np.random.default_rng(seed)
    return np.stack([rng.integers(0, s, n) for s in shape], axis=-1)


@pytest.mark.slow
def test_grid_matches_point_by_point_core(grid):
    index = random_points(grid.valid.shape, 120, seed=1)
    p = pointwise(AXES, {}, index)
    sel = {d: xr.DataArray(index[:, i], dims="pt") for i, d in enumerate(grid.valid.dims)}
    at = grid.isel(sel)  # λ-free variables broadcast away their missing λ index
    eq = tj.equilibrium(p)
    mode = tj.least_stable_mode(p)
    # Booleans exactly; floats to round-off (XLA may round a last bit differently for
    # a different array shape).
    np.testing.assert_array_equal(at.stable.values, np.asarray(tj.is_stable(p)))
    np.testing.assert_array_equal(at.valid.values, np.asarray(eq.valid))
    assert at.valid.values.any() and (~at.valid.values).any() and at.stable.values.any()
    ok = np.asarray(eq.valid)
    for name, ref in [("growth_rate", mode.growth_rate), ("frequency", mode.frequency)]:
        np.testing.assert_allclose(at[name].values, np.asarray(ref), rtol=1e-11, atol=1e-17)
        assert np.isnan(at[name].values[~ok]).all()
    for name, ref in [
        ("lambda_crit", tj.lambda_crit(p)),
        ("lambda_crit_approx", tj.lambda_crit_approx(p)),
        ("X", eq.X),
        ("Z", eq.Z),
        ("l", eq.l),
        ("tension_m", eq.tension_m),
        ("strain", eq.strain),
    ]:
        got = at[name].values
        ref = np.asarray(ref)
        # The steady state exists independently of λ: λ-free variables are defined
        # even at the invalid λ < 0 (where the pointwise kernels return NaN).
        rows = p.lam >= 0
        np.testing.assert_allclose(got[rows], ref[rows], rtol=1e-12, atol=0)
        assert np.array_equal(np.isnan(got[rows]), np.isnan(ref[rows]))


def test_stable_from_lambda_form_equals_elementwise_is_stable():
    # Over a λ axis, `stable` is stable_in_lambda(lambda_form(p), λ) with the form
    # computed once per EA/m; it must equal the elementwise is_stable exactly.
    ea = np.geomspace(0.45, 150.0, 37)
    lam = np.geomspace(1e-7, 1e-3, 301)
    ds = tj.sweep({"lam": lam, "ea_m": ea}, quantities=["stable"], quiet=True)
    L, E = np.meshgrid(lam, ea, indexing="ij")
    elementwise = np.asarray(tj.is_stable(tj.Params.paper(lam=L, ea_m=E)))
    np.testing.assert_array_equal(ds.stable.values, elementwise)
    assert 0.2 < elementwise.mean() < 0.8


def test_stable_at_round_off_ties_differs_only_within_round_off():
    # On λ = λ* and one ulp either side, Δ3 is zero to round-off, and XLA's CPU
    # backend fuses multiply-adds (FMA) differently for differently shaped
    # programs, so the two routes may round the last bit of Δ3 differently.  Any
    # disagreement must be such a tie: λ within 1e-12 of λ*.
    ea = np.geomspace(0.45, 150.0, 13)
    crit = np.asarray(tj.lambda_crit(tj.Params.paper(ea_m=ea)))
    ties = np.concatenate([crit, np.nextafter(crit, 0), np.nextafter(crit, 1)])
    lam = np.unique(np.concatenate([ties, np.geomspace(1e-7, 1e-3, 40)]))
    ds = tj.sweep({"lam": lam, "ea_m": ea}, quantities=["stable"], quiet=True)
    L, E = np.meshgrid(lam, ea, indexing="ij")
    elementwise = np.asarray(tj.is_stable(tj.Params.paper(lam=L, ea_m=E)))
    differ = ds.stable.values != elementwise
    near = np.abs(L / crit[None, :] - 1) < 1e-12
    assert not (differ & ~near).any()
    assert differ.sum() <= near.sum() // 4


def test_chunked_equals_unchunked_bit_for_bit(grid):
    # 2 tiles per chunk (chunk_size=1 is rounded up to the minimum) against all 4.
    chunked = tj.sweep(AXES, quiet=True, chunk_size=1)
    assert_bit_identical(grid, chunked)


def test_a_chunk_whose_main_path_failed_is_computed_again_with_the_guard(grid, monkeypatch):
    # The chunks run the spectrum's main path alone (no guard's temporaries in the
    # program) and report whether it failed anywhere; such a chunk runs again guarded.
    # With a zero split tolerance every point fails: the guard must answer each one,
    # with the bits of the kernels' own guarded program at those points.
    import jax

    import tetherjax._spectrum.split as split
    import tetherjax._sweep.tiles as tiles

    calls = []
    dispatch = tiles._Kernel._dispatch
    monkeypatch.setattr(tiles._Kernel, "_dispatch",
                        lambda self, f, p, guarded: calls.append(guarded) or dispatch(self, f, p, guarded))
    normal = tj.sweep(AXES, quantities=["growth_rate", "frequency"], quiet=True, chunk_size=1)
    assert calls and not any(calls)  # unguarded throughout: nothing failed
    assert_bit_identical(normal[["growth_rate", "frequency", "valid"]],
                         grid[["growth_rate", "frequency", "valid"]])
    monkeypatch.setattr(split, "SPLIT_TOLERANCE", -1.0)
    jax.clear_caches()
    try:
        calls.clear()
        forced = tj.sweep(AXES, quantities=["growth_rate", "frequency"], quiet=True, chunk_size=1)
        assert calls.count(True) == calls.count(False) >= 2  # every chunk again, guarded
        index = random_points(forced.growth_rate.shape, 300, seed=3)
        q = pointwise({n: forced[n].values for n in forced.growth_rate.dims}, {}, index)
        mode = jax.jit(tj.least_stable_mode)(q)
        at = tuple(index.T)
        np.testing.assert_array_equal(forced.growth_rate.values[at], np.asarray(mode.growth_rate))
        np.testing.assert_array_equal(forced.frequency.values[at], np.asarray(mode.frequency))
        valid = forced.valid.values
        assert np.isfinite(forced.growth_rate.values[valid]).all()
    finally:
        monkeypatch.undo()
        jax.clear_caches()


@pytest.mark.parametrize(
    "order",
    [("lam", "ea_m", "rho_cds_m"), ("rho_cds_m", "ea_m", "lam"), ("ea_m", "rho_cds_m"), ("lam",)],
)
@pytest.mark.slow
def test_every_layout_and_chunk_size(order):
    axes = {name: {"lam": LAM, "ea_m": EA, "rho_cds_m": RHO}[name] for name in order}
    quantities = ["stable", "lambda_crit", "X"]
    whole = tj.sweep(axes, quantities=quantities, quiet=True, chunk_size=10**6)
    for chunk in (1,):
        assert_bit_identical(whole, tj.sweep(axes, quantities=quantities, quiet=True, chunk_size=chunk))
    index = random_points(whole.valid.shape, 60, seed=2)
    p = pointwise(axes, {}, index)
    sel = {d: xr.DataArray(index[:, i], dims="pt") for i, d in enumerate(whole.valid.dims)}
    np.testing.assert_array_equal(whole.isel(sel).stable.values, np.asarray(tj.is_stable(p)))
    assert whole.stable.dims == order
    assert whole.lambda_crit.dims == tuple(d for d in order if d != "lam")


def test_fixed_fields_and_defaults():
    fixed = {"rho_cds_m": 4e-9, "l0": 5e4, "lam": 3e-5}
    ds = tj.sweep({"ea_m": EA}, fixed, quantities=["stable", "lambda_crit_approx", "X"], quiet=True)
    p = tj.Params.paper(ea_m=EA, **fixed)
    np.testing.assert_array_equal(ds.stable.values, np.asarray(tj.is_stable(p)))
    np.testing.assert_allclose(ds.X.values, np.asarray(tj.equilibrium(p).X), rtol=1e-12)
    np.testing.assert_allclose(ds.lambda_crit_approx.values, np.asarray(tj.lambda_crit_approx(p)), rtol=1e-12)
    # λ fixed: λ-free variables still have every dimension.
    assert ds.X.dims == ("ea_m",)
    assert ds.attrs["fixed_rho_cds_m"] == 4e-9 and ds.attrs["fixed_l0"] == 5e4
    assert ds.attrs["fixed_radius"] == tj._model.params.PAPER["radius"]
    assert "rho_cds_m = 4e-09 1/m" in ds.attrs["fixed_parameters"]


def test_dataset_labels(grid):
    assert tuple(grid.sizes) == ("ea_m", "lam", "rho_cds_m")
    for name in AXES:
        assert grid[name].attrs["units"] == tj.UNITS[name]
        assert grid[name].attrs["spacing"] in ("log", "linear")
        np.testing.assert_array_equal(grid[name].values, AXES[name])
    assert grid.ea_m.attrs["spacing"] == "log" and grid.lam.attrs["spacing"] == "linear"
    assert list(grid.data_vars) == list(QUANTITIES)
    units = {"growth_rate": "1/s", "frequency": "rad/s", "lambda_crit": "1/m", "X": "m", "tension_m": "N/kg"}
    for name, unit in units.items():
        assert grid[name].attrs["units"] == unit
    assert grid.stable.dtype == bool and grid.valid.dtype == bool
    for name in LAMBDA_FREE:
        assert grid[name].dims == ("ea_m", "rho_cds_m")
    assert grid.attrs["tetherjax_version"] == tj.__version__
    assert grid.attrs["swept"] == "ea_m lam rho_cds_m"
    assert "Eq. (21)" in grid.lambda_crit_approx.attrs["long_name"]


def test_quantities_subset_keeps_valid():
    ds = tj.sweep({"lam": LAM[:4], "ea_m": EA[:3]}, quantities="lambda_crit", quiet=True)
    assert set(ds.data_vars) == {"lambda_crit", "valid"}


def test_lambda_crit_separates_stable_from_unstable(grid):
    # At each (EA/m, ρ) the stable λ are those below λ* (the interval's lower end is
    # 0 throughout this domain), so the λ-free λ* and the per-point classification
    # must agree wherever λ is not within round-off of λ*.
    lam = grid.lam.where(grid.lam >= 0)
    below = lam < grid.lambda_crit * (1 - 1e-9)
    above = lam > grid.lambda_crit * (1 + 1e-9)
    assert bool((grid.stable | ~below | ~grid.valid).all())
    assert not bool((grid.stable & above).any())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"axes": {"lambda": [1e-5]}}, "not a Params field"),
        ({"axes": {"lam": [[1e-5, 2e-5]]}}, "1-D"),
        ({"axes": {"lam": []}}, "non-empty"),
        ({"axes": {"lam": [1e-5, np.nan]}}, "non-finite"),
        ({"axes": {"lam": ["a"]}}, "real numbers"),
        ({"axes": {}}, "non-empty mapping"),
        ({"axes": {"lam": [1e-5]}, "fixed": {"lam": 2e-5}}, "both swept"),
        ({"axes": {"lam": [1e-5]}, "fixed": {"ea": 2.0}}, "not a Params field"),
        ({"axes": {"lam": [1e-5]}, "fixed": {"ea_m": -2.0}}, "ea_m = -2.0"),
        ({"axes": {"lam": [1e-5]}, "fixed": {"ea_m": "20"}}, "real number"),
        ({"axes": {"lam": [1e-5]}, "quantities": ["growth"]}, "unknown quantity 'growth'"),
        ({"axes": {"lam": [1e-5]}, "chunk_size": 0}, "chunk_size"),
        ({"axes": {"lam": [1e-5]}, "chunk_size": 2.5}, "chunk_size"),
        ({"axes": {"lam": [1e-5]}, "spacing": {"lam": "logarithmic"}}, "spacing"),
        ({"axes": {"lam": [1e-5]}, "spacing": {"ea_m": "log"}}, "spacing"),
    ],
)
def test_bad_input_is_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        tj.sweep(quiet=True, **kwargs)


def test_host_memory_stays_at_the_output_size():
    # numpy's allocations are visible to tracemalloc; XLA's are not.  A sweep must
    # allocate its outputs and O(chunk) more, never an N-D copy of its inputs
    # (one float64 copy of a 64³ grid would be 2 MiB).
    axes = {"lam": np.geomspace(1e-7, 1e-3, 64), "ea_m": np.geomspace(0.5, 100, 64), "rho_cds_m": np.geomspace(1e-11, 1e-8, 64)}
    tj.sweep(axes, quantities=["stable"], quiet=True, chunk_size=4096)  # compile first
    tracemalloc.start()
    ds = tj.sweep(axes, quantities=["stable"], quiet=True, chunk_size=4096)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    output = ds.stable.nbytes + ds.valid.nbytes
    assert output == 2 * 64**3
    assert peak < output + 256 * 1024, (peak, output)


def test_import_tetherjax_stays_light():
    code = "import sys, tetherjax; print('xarray' in sys.modules, 'matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_sweeps_carry_the_model_assumption_flag():
    """Issue 11: ``assumptions_ok`` (λ-free) is tj.assumptions_hold at every point."""
    l0 = np.geomspace(1e4, 6e6, 9)
    ea = np.geomspace(50.0, 1e7, 5)
    ds = tj.sweep({"l0": l0, "ea_m": ea, "lam": LAM[:3]}, quiet=True)
    assert ds.assumptions_ok.dims == ("l0", "ea_m") and ds.assumptions_ok.dtype == bool
    p = tj.Params.paper(l0=jnp.asarray(l0)[:, None], ea_m=jnp.asarray(ea)[None, :])
    expected = np.asarray(tj.assumptions_hold(p))
    np.testing.assert_array_equal(ds.assumptions_ok.values, expected)
    assert expected.any() and not expected.all()
    assert "l_s / R <= 0.05" in ds.assumptions_ok.attrs["long_name"]
