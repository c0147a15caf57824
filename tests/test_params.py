"""Params: pytree behaviour, broadcasting, scalar validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax._model.params import PAPER


def test_paper_values_and_overrides():
    p = tj.Params.paper()
    assert p.as_dict() == PAPER
    q = tj.Params.paper(lam=2e-5)
    assert q.lam == 2e-5 and q.ea_m == 20.0
    with pytest.raises(TypeError, match="unknown Params field"):
        tj.Params.paper(lambda_=1.0)


def test_replace_returns_copy():
    p = tj.Params.paper()
    q = p.replace(ea_m=50.0)
    assert p.ea_m == 20.0 and q.ea_m == 50.0
    assert p._replace(lam=1e-5).lam == 1e-5


def test_is_a_pytree_and_unflatten_skips_validation():
    p = tj.Params.paper()
    leaves, treedef = jax.tree.flatten(p)
    assert len(leaves) == 7
    # Gradients can be negative numbers: unflattening must not validate.
    neg = jax.tree.unflatten(treedef, [-1.0] * 7)
    assert neg.ea_m == -1.0
    g = jax.grad(lambda q: tj.lambda_crit(q))(p)
    assert isinstance(g, tj.Params)


def test_broadcast_shape_and_float64():
    p = tj.Params.paper(lam=np.linspace(1e-5, 1e-4, 3, dtype=np.float32)[:, None], ea_m=jnp.ones(4) * 20)
    assert p.shape == (3, 4)
    b = p.broadcast()
    for f in tj.FIELDS:
        assert getattr(b, f).shape == (3, 4)
        assert getattr(b, f).dtype == jnp.float64


@pytest.mark.parametrize(
    "field, value, fragment",
    [
        ("ea_m", -1.0, "ea_m = -1.0 N/kg"),
        ("ea_m", 0.0, "ea_m = 0.0"),
        ("ea_m", 0.3, "3 ω² l0"),
        ("rho_cds_m", -1e-9, "rho_cds_m = -1e-09"),
        ("rho_cds_m", 1e-6, "trail"),
        ("lam", -1e-5, "lam = -1e-05"),
        ("lam", float("nan"), "lam = nan"),
        ("l0", 0.0, "l0 = 0.0 m"),
        ("radius", -6.6e6, "radius"),
        ("omega", 0.0, "omega = 0.0"),
        ("omega_earth", 2e-3, "omega_earth"),
        ("ea_m", float("inf"), "ea_m = inf"),
    ],
)
def test_scalar_validation_names_parameter_and_range(field, value, fragment):
    with pytest.raises(tj.ParameterError) as info:
        tj.Params.paper(**{field: value})
    message = str(info.value)
    assert fragment in message
    assert "range" in message or "must" in message


def test_arrays_are_not_validated():
    p = tj.Params.paper(ea_m=jnp.array([-1.0, 20.0]))
    assert p.shape == (2,)


# --- issue 11: fields that are not real numbers are refused, naming the field -------


@pytest.mark.parametrize(
    "field, value, what",
    [
        ("lam", "1e-4", "string"),
        ("lam", None, "None"),
        ("ea_m", True, "boolean"),
        ("l0", np.array([True, False]), "boolean array"),
        ("radius", np.array(["6.6e6"]), "dtype"),
    ],
)
def test_params_refuses_values_that_are_not_real_numbers(field, value, what):
    with pytest.raises(tj.ParameterError, match=rf"field {field} .*{what}"):
        tj.Params.paper(**{field: value})
    with pytest.raises(TypeError):
        tj.Params.paper(**{field: value})


def test_params_still_takes_numbers_lists_and_arrays():
    assert tj.Params.paper(lam=2).lam == 2
    assert tj.Params.paper(lam=[1e-4, 2e-4]).shape == (2,)
    assert tj.Params.paper(l0=np.float32(1e5)).shape == ()
    assert jax.jit(lambda q: tj.Params.paper(lam=q).lam)(1e-4) == 1e-4


def test_list_fields_become_one_array_without_deprecation_warnings():
    """A list is data: one float64 array, not a pytree of scalars (JAX warned, and will
    refuse, lists passed to its shape functions)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        p = tj.Params.paper(lam=[1e-4, 2e-4], ea_m=[[10.0], [20.0]])
        assert isinstance(p.lam, np.ndarray) and p.lam.dtype == np.float64
        assert len(jax.tree.leaves(p)) == len(tj.FIELDS)
        np.testing.assert_array_equal(np.asarray(tj.is_stable(p)),
                                      np.asarray(tj.is_stable(p.replace(lam=np.array([1e-4, 2e-4]),
                                                                        ea_m=np.array([[10.0], [20.0]])))))
