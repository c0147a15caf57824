"""Tile-by-tile evaluation of elementwise kernels with loops (tetherjax._numerics.tiles):
the answer at a point never depends on the tiling."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tetherjax._boundary import search
from tetherjax._numerics.tiles import map_tiles
from tests.domain import random_params


def _same(a, b) -> bool:
    """Bit for bit, NaN where NaN, the same shape."""
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_map_tiles_pads_cuts_and_keeps_the_shape():
    x = jnp.arange(2 * 3 * 7, dtype=jnp.float64).reshape(2, 3, 7)
    out = map_tiles(lambda v, w: (v * 2.0, v + w), x, x, tile=5)  # 42 points, 9 tiles
    assert _same(out[0], 2.0 * x) and _same(out[1], 2.0 * x)
    # one tile or less: a direct call
    assert _same(map_tiles(lambda v: v + 1.0, x, tile=64), x + 1.0)


@pytest.mark.parametrize("name", ["ea_m", "rho_cds_m", "l0"])
def test_the_tiled_boundary_solve_is_the_batch_wide_solve_bit_for_bit(name):
    """Random points of the whole domain and its edges (brackets that leave the domain,
    no crossings, several): values, flags, counts and sides identical whatever the
    tile, a last tile of padding included."""
    rng = np.random.default_rng(7)
    p = random_params(rng, 1500)
    edges = random_params(rng, 500, near_edge=True)
    p = jax.tree.map(lambda a, b: jnp.concatenate([jnp.asarray(a), jnp.asarray(b)]), p, edges)
    # Each point's bracket a decade either side of its own value, one in four a
    # narrow one, so that the batch holds crossings, none and brackets leaving the domain.
    y = np.asarray(getattr(p, name))
    width = np.where(rng.uniform(size=y.shape) < 0.25, 1.5, 10.0)
    lo, hi = y / width, y * width
    index = search._field_index(name)
    p, lo, hi = search._broadcast_inputs(p, lo, hi)
    whole = jax.jit(lambda q, a, b: search._solve_points(q, index, a, b, 33))(p, lo, hi)
    for tile in (96,):  # 2000 points: 21 tiles, the last one padded
        tiled = jax.jit(lambda q, a, b: map_tiles(
            lambda q, a, b: search._solve_points(q, index, a, b, 33), q, a, b, tile=tile))(p, lo, hi)  # fmt: skip
        for field in whole._fields:
            assert _same(getattr(tiled, field), getattr(whole, field)), (name, tile, field)
    flags = set(np.asarray(whole.flag).tolist())
    assert {0, 1}.issubset(flags), flags  # the batch holds solved points and failures


def test_a_models_answer_does_not_depend_on_where_the_point_sits(monkeypatch):
    """The generic engine runs its one-point pipeline tile by tile: a batch of four
    tiles and a bit (the last padded) and the same points in another order give the
    same verdicts and growth rates, for a Newton steady state (note_newton) with its
    polynomial roots.  To round-off, not bit for bit: XLA's batched small matrix
    products (the Newton step's) round differently at different positions of a batch
    (measured on this batch: 18 of its 269 points tiled, 2 untiled, by ~3e-14
    relative)."""
    from tetherjax import _numerics
    from tetherjax.models import note_newton
    from tests.domain import note_groups

    monkeypatch.setattr(_numerics.tiles, "TILE", 64)
    p = note_groups(np.random.default_rng(3), 4 * 64 + 13)
    q = note_newton.params(**{f: jnp.asarray(getattr(p, f)) for f in ("lam", "ea_m", "rho_cds_m")})
    q = q.broadcast()
    order = np.random.default_rng(4).permutation(4 * 64 + 13)
    shuffled = jax.tree.map(lambda v: v[order], q)
    growth = jax.jit(note_newton.growth_rate)
    stable = jax.jit(note_newton.is_stable)
    g, g_shuffled = np.asarray(growth(q))[order], np.asarray(growth(shuffled))
    assert np.isfinite(g).mean() > 0.9
    np.testing.assert_allclose(g_shuffled, g, rtol=1e-9, atol=1e-12 * np.nanmax(np.abs(g)))
    assert np.array_equal(np.asarray(stable(q))[order], np.asarray(stable(shuffled)))


def test_a_growth_rate_that_does_not_exist_is_nan_in_a_tiled_batch():
    """Invalid points (NaN, non-physical EA/m) in a batch of more than one tile: NaN
    growth rates and eigenvalues, False verdicts, never ±inf (XLA:CPU's max reduction
    inside the tiles' loop drops NaN: it read -inf before the reduction was guarded)."""
    from tetherjax import _numerics
    from tetherjax.models import note_newton

    ea = jnp.full(_numerics.tiles.TILE + 100, 50.0).at[0].set(jnp.nan).at[1].set(-3.0).at[-1].set(jnp.nan)
    q = note_newton.params(ea_m=ea).broadcast()
    growth = np.asarray(note_newton.growth_rate(q))
    bad = np.array([0, 1, len(ea) - 1])
    assert np.isnan(growth[bad]).all(), growth[bad]
    assert np.isfinite(np.delete(growth, bad)).all()
    assert np.isnan(np.asarray(note_newton.eigenvalues(q))[bad]).all()
    assert not np.asarray(note_newton.is_stable(q))[bad].any()
