"""A user's own model for tetherjax's generic engine: the Lorenz system.

    PYTHONPATH=examples tetherjax sweep examples/lorenz.toml --allow-import
    PYTHONPATH=examples tetherjax model-boundary --model user_models:lorenz --solve-for r --lo 2 --hi 100
"""

import jax.numpy as jnp

import tetherjax as tj


def lorenz_field(t, x, p):  # diffrax's convention: f(t, state, args)
    return jnp.stack([
        p["sigma"] * (x[1] - x[0]),
        x[0] * (p["r"] - x[2]) - x[1],
        x[0] * x[1] - p["b"] * x[2],
    ])  # fmt: skip


def near_c_plus(p):  # Newton starts here (10 % off the equilibrium C+)
    c = jnp.sqrt(p["b"] * (p["r"] - 1.0))
    return jnp.stack([1.1 * c, 0.9 * c, p["r"] - 1.0])


lorenz = tj.Model(
    name="lorenz", vector_field=lorenz_field,
    parameters={"sigma": 10.0, "r": 28.0, "b": 8 / 3},
    initial_guess=near_c_plus, ranges={"r": (1.0, float("inf"), False)},
    state_names=("x", "y", "z"),
)  # fmt: skip
