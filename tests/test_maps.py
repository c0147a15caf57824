"""Stability maps: what they show (the data behind each artist, the boundaries, the
labels), that they render, and the panel and slice logic."""

import numpy as np
import pytest
from matplotlib import colors

import tetherjax as tj
from tetherjax._output.maps import (
    APPROX_LABEL,
    EXACT_CONTOUR_LABEL,
    EXACT_LABEL,
    GROWTH_CONTOUR_LABEL,
    INVALID_LABEL,
    format_value,
    plot_map,
)

LAM = np.geomspace(1e-7, 1e-3, 24)
EA = np.geomspace(0.3, 200.0, 18)
RHO = np.array([1e-9, 2e-9, 4e-9, 8e-9, 1.6e-8, 2e-8, 3e-8])


@pytest.fixture(scope="module")
def cube():
    """One λ × EA/m × ρ sweep serves every test: its planes are the 2-D maps."""
    return tj.sweep({"lam": LAM, "ea_m": EA, "rho_cds_m": RHO}, quiet=True)


def artists(fig, gid):
    found = []
    for ax in fig.axes:
        found += [a for a in ax.get_children() if a.get_gid() == gid]
    return found


def legend_texts(fig):
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def panels(fig):
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]


@pytest.mark.slow
def test_lambda_ea_plane_shows_the_data_and_both_boundaries(cube, tmp_path):
    plane = cube.sel(rho_cds_m=2e-9)
    fig = plot_map(plane, "ea_m", "lam", "growth_rate", path=tmp_path / "m.png")
    (mesh,) = artists(fig, "quantity")
    shown = mesh.get_array().reshape(LAM.size, EA.size)  # rows λ, columns EA/m
    expected = plane.growth_rate.transpose("lam", "ea_m").values
    valid = plane.valid.transpose("lam", "ea_m").values
    np.testing.assert_array_equal(np.ma.getmaskarray(shown), ~valid)
    np.testing.assert_array_equal(shown.compressed(), expected[valid])
    # Grey cells exactly where there is no steady state (EA/m < 3 ω² l0).
    (grey,) = artists(fig, "invalid")
    np.testing.assert_array_equal(~np.ma.getmaskarray(grey.get_array().reshape(valid.shape)), ~valid)
    assert (~valid).any() and np.all(EA[~valid.any(axis=0)] < 3 * 1.18e-3**2 * 1e5)
    # The curves are λ*(EA/m), exact and Eq. (21), checked against the core kernels.
    (exact,) = artists(fig, "lambda_crit")
    (approx,) = artists(fig, "lambda_crit_approx")
    np.testing.assert_array_equal(exact.get_xdata(), EA)
    p = tj.Params.paper(ea_m=EA, rho_cds_m=2e-9)
    np.testing.assert_allclose(exact.get_ydata(), np.asarray(tj.lambda_crit(p)), rtol=1e-12)
    np.testing.assert_allclose(approx.get_ydata(), np.asarray(tj.lambda_crit_approx(p)), rtol=1e-12)
    assert approx.get_linestyle() == "--"
    # Labels a reader needs without the code.
    assert set(legend_texts(fig)) >= {EXACT_LABEL, APPROX_LABEL, INVALID_LABEL}
    (ax,) = panels(fig)
    assert "EA/m" in ax.get_xlabel() and "(N/kg)" in ax.get_xlabel()
    assert "lambda" in ax.get_ylabel() and "(1/m)" in ax.get_ylabel()
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "Growth rate" in fig._suptitle.get_text() and "2" in fig._suptitle.get_text()
    colorbar = [a for a in fig.axes if a.get_label() == "<colorbar>"]
    assert colorbar and "unstable" in colorbar[0].get_ylabel()
    png = (tmp_path / "m.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_growth_rate_colours_read_stable_and_unstable(cube):
    fig = plot_map(cube.sel(rho_cds_m=2e-9), quantity="growth_rate")
    (mesh,) = artists(fig, "quantity")
    norm = mesh.norm
    assert isinstance(norm, colors.SymLogNorm) and norm.vmin == -norm.vmax
    rgba = mesh.cmap(norm(np.array([-1e-4, 0.0, 1e-4])))
    blue, white, red = rgba
    assert blue[2] > blue[0] and red[0] > red[2]  # decaying blue, growing red
    assert np.all(white[:3] > 0.9)  # the boundary (rate 0) is white


def test_stable_map_uses_two_colours(cube):
    fig = plot_map(cube.sel(rho_cds_m=4e-9), quantity="stable")
    (mesh,) = artists(fig, "quantity")
    shown = mesh.get_array()
    assert set(np.unique(shown.compressed())) == {0.0, 1.0}
    assert {"stable", "unstable"} <= set(legend_texts(fig))


def test_third_axis_gives_small_multiples(cube):
    fig = plot_map(cube, "ea_m", "lam")
    shown = panels(fig)
    assert len(shown) == 6  # 7 values, capped at 6, ends included
    titles = [ax.get_title() for ax in shown]
    assert format_value(RHO[0]) in titles[0] and format_value(RHO[-1]) in titles[-1]
    assert len(artists(fig, "lambda_crit")) == 6
    # Each panel shows its own slice.
    meshes = artists(fig, "quantity")
    last = meshes[-1].get_array().reshape(LAM.size, EA.size)
    np.testing.assert_array_equal(last.compressed(), cube.growth_rate.isel(rho_cds_m=-1).transpose("lam", "ea_m").values[~last.mask])
    fig = plot_map(cube, "ea_m", "lam", panels=3)
    assert len(panels(fig)) == 3


def test_slice_picks_the_nearest_value(cube):
    fig = plot_map(cube, "ea_m", "lam", slice={"rho_cds_m": 3.7e-9})
    assert len(panels(fig)) == 1
    assert format_value(4e-9) in fig._suptitle.get_text()
    (exact,) = artists(fig, "lambda_crit")
    np.testing.assert_array_equal(exact.get_ydata(), cube.lambda_crit.sel(rho_cds_m=4e-9).values)


def test_plane_without_lambda_draws_the_boundary_contours(cube):
    # EA/m × ρ at one λ: the exact boundary is where λ* = λ, drawn as a contour;
    # its vertices must lie on λ*(EA/m, ρ) = λ within the grid's resolution.
    lam = float(cube.lam.values[12])
    fig = plot_map(cube.isel(lam=12), "ea_m", "rho_cds_m")
    (contour,) = artists(fig, "stable_contour")
    assert artists(fig, "approx_contour")
    vertices = np.concatenate([path.vertices for path in contour.get_paths()])
    p = tj.Params.paper(ea_m=vertices[:, 0], rho_cds_m=vertices[:, 1])
    crit = np.asarray(tj.lambda_crit(p))
    assert vertices.shape[0] > 5
    np.testing.assert_allclose(crit, lam, rtol=0.1)
    assert EXACT_CONTOUR_LABEL in legend_texts(fig) and APPROX_LABEL in legend_texts(fig)
    assert "lambda" in fig._suptitle.get_text()  # the plane's λ is stated


def test_a_model_map_draws_the_solved_boundary_in_the_models_units():
    # A dimensionless self-excited oscillator: its Hopf boundary is μ = ζ exactly. The
    # map draws the zero level of the growth rate between grid points (not the
    # staircase of the 0/1 classification), labels the axes without a "(1)" unit and
    # its growth rate per the model's time unit, not 1/s.
    import jax.numpy as jnp

    def f(t, x, p):
        return jnp.stack([x[1], (p["mu"] - p["zeta"]) * x[1] - x[0] ** 2 * x[1] - x[0]])

    model = tj.Model(name="osc", vector_field=f, parameters={"mu": 0.0, "zeta": 0.05},
                     equilibrium=lambda p: jnp.zeros(2) * p["mu"])
    ds = tj.sweep({"mu": np.linspace(-0.2, 0.3, 41), "zeta": np.linspace(0.0, 0.2, 33)}, model=model,
                  quiet=True)
    fig = plot_map(ds, "mu", "zeta")
    (contour,) = artists(fig, "growth_contour")
    vertices = np.concatenate([path.vertices for path in contour.get_paths()])
    assert vertices.shape[0] > 5
    # Linear interpolation of a growth rate that is linear across μ = ζ: on the line.
    np.testing.assert_allclose(vertices[:, 0], vertices[:, 1], atol=1e-9)
    assert GROWTH_CONTOUR_LABEL in legend_texts(fig) and not artists(fig, "stable_contour")
    (panel,) = panels(fig)
    assert (panel.get_xlabel(), panel.get_ylabel()) == ("mu", "zeta")
    colorbar = [a for a in fig.axes if a.get_label() == "<colorbar>"]
    assert "(1/time)" in colorbar[0].get_ylabel() and "1/s" not in colorbar[0].get_ylabel()


def test_one_dimensional_sweep_is_a_line(cube):
    fig = plot_map(cube.sel(ea_m=EA[10], rho_cds_m=2e-9), "lam", None, "growth_rate")
    (line,) = artists(fig, "quantity")
    np.testing.assert_array_equal(line.get_xdata(), LAM)
    (mark,) = artists(fig, "lambda_crit")
    assert mark.get_xdata()[0] == pytest.approx(float(cube.lambda_crit.sel(ea_m=EA[10], rho_cds_m=2e-9)))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"quantity": "wobble"}, "quantity 'wobble' is not in the Dataset"),
        ({"x": "radius", "y": "lam"}, "not a swept axis"),
        ({"x": "lam", "y": "lam"}, "different from y"),
        ({"slice": {"l0": 1e5}}, "not swept"),
        ({"x": "ea_m", "y": "lam", "slice": {"lam": 1e-5}}, "axis of the plot"),
    ],
)
def test_bad_plot_requests(cube, kwargs, match):
    with pytest.raises(ValueError, match=match):
        plot_map(cube, **kwargs)


def test_format_value():
    assert format_value(2e-9) == r"$2\times10^{-9}$"
    assert format_value(1e-5) == r"$10^{-5}$"
    assert format_value(20.0) == "20"
