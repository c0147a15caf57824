"""Division, roots and fusion control from tetherjax._numerics: exactness against the
hardware operations, IEEE special values, derivatives, and the compiled structure
that the spectrum kernel's speed rests on (one main fusion)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax._numerics.arithmetic import cube_root, reciprocal, sqrt, unchecked_reciprocal, unchecked_sqrt
from tetherjax._numerics.compilation import kernel_jit
from tetherjax._numerics.fusion import materialised


def _log_uniform(n, lo=-300.0, hi=300.0, seed=0, signed=False):
    rng = np.random.default_rng(seed)
    x = 10 ** rng.uniform(lo, hi, n)
    return x * np.where(rng.uniform(size=n) < 0.5, -1.0, 1.0) if signed else x


def test_reciprocal_is_correctly_rounded():
    x = _log_uniform(200_000, signed=True)
    np.testing.assert_array_equal(np.asarray(jax.jit(reciprocal)(x)), 1.0 / x)
    y = _log_uniform(200_000, -250.0, 250.0, seed=1, signed=True)
    fast = np.asarray(jax.jit(unchecked_reciprocal)(y))
    assert np.max(np.abs(fast - 1.0 / y) / np.spacing(np.abs(1.0 / y))) <= 1.0  # one step fewer: within 1 ulp
    assert np.mean(fast == 1.0 / y) > 0.99


def test_reciprocal_special_values_match_the_division():
    x = jnp.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-310, 2.0**-1022, 1e308, -3.0])
    ours = np.asarray(jax.jit(reciprocal)(x))
    ref = np.asarray(jax.jit(lambda v: 1.0 / v)(x))  # XLA's own (flushes subnormals)
    np.testing.assert_array_equal(ours, ref)
    assert np.signbit(ours[1])


def test_sqrt_within_two_ulp_and_special_values():
    x = _log_uniform(200_000)
    ours = np.asarray(jax.jit(sqrt)(x))
    ref = np.sqrt(x)
    assert np.max(np.abs(ours - ref) / np.spacing(ref)) <= 2.0
    assert np.max(np.abs(ours / ref - 1.0)) < 4e-16
    assert np.mean(ours == ref) > 0.99
    np.testing.assert_array_equal(np.asarray(jax.jit(unchecked_sqrt)(x[x > 1e-270])), np.asarray(jax.jit(sqrt)(x[x > 1e-270])))
    tiny = x[x < 1e-272]
    assert tiny.size and np.max(np.abs(np.asarray(jax.jit(unchecked_sqrt)(tiny)) / np.sqrt(tiny) - 1.0)) < 4e-11
    special = jnp.array([0.0, -0.0, np.inf, -1.0, np.nan, 4.0])
    np.testing.assert_array_equal(np.asarray(jax.jit(sqrt)(special)), np.asarray(jax.jit(jnp.sqrt)(special)))


def test_cube_root():
    x = _log_uniform(200_000, signed=True, seed=3)
    ours = np.asarray(jax.jit(cube_root)(x))
    np.testing.assert_allclose(ours, np.cbrt(x), rtol=1e-15, atol=0)
    assert float(cube_root(0.0)) == 0.0


@pytest.mark.parametrize("fn, exact", [(reciprocal, lambda x: -1.0 / x**2), (sqrt, lambda x: 0.5 / np.sqrt(x)),
                                       (cube_root, lambda x: 1.0 / (3.0 * np.cbrt(x) ** 2)),
                                       (unchecked_reciprocal, lambda x: -1.0 / x**2)])
def test_derivatives_are_those_of_the_exact_functions(fn, exact):
    x = _log_uniform(1000, -10.0, 10.0, seed=4)
    np.testing.assert_allclose(np.asarray(jax.vmap(jax.grad(fn))(x)), exact(x), rtol=1e-14)
    _, t = jax.jvp(fn, (jnp.asarray(x),), (jnp.ones_like(x),))
    np.testing.assert_allclose(np.asarray(t), exact(x), rtol=1e-14)


def test_materialised_is_the_identity_bit_for_bit():
    x = jnp.array([1.0, -0.0, np.inf, -np.inf, np.nan, 5e-300, np.finfo(np.float64).max])
    out = np.asarray(jax.jit(materialised)(x))
    assert out.tobytes() == np.asarray(x).tobytes()
    finite = np.array([1.0, -2.5, 0.0, 5e-300, np.finfo(np.float64).max, -3e-300])  # normal numbers
    z = jax.lax.complex(jnp.asarray(finite), jnp.asarray(finite[::-1]))
    np.testing.assert_array_equal(np.asarray(jax.jit(materialised)(z)), np.asarray(z))
    # The kernels' complex values: finite, NaN + NaN j, or the failure mark FAILED + 0j.
    special = jax.lax.complex(jnp.array([np.nan, np.finfo(np.float64).max]), jnp.array([np.nan, 0.0]))
    out = np.asarray(jax.jit(materialised)(special))
    assert np.isnan(out[0].real) and np.isnan(out[0].imag) and out[1] == complex(np.finfo(np.float64).max, 0.0)
    assert materialised(jnp.array([True, False])).dtype == jnp.bool_


def _entry_fusions(compiled_text: str) -> int:
    entry = compiled_text[compiled_text.index("\nENTRY"):]
    entry = entry[: entry.index("\n}")]
    return len(re.findall(r" fusion\(", entry))


@pytest.mark.slow
def test_growth_rate_compiles_to_one_main_fusion():
    """The speed of the spectrum kernel rests on its main path being one XLA fusion
    (one pass over memory): the main fusion, the failure test, a short reduction for
    the guard's predicate, and nothing else outside the guard's branch.  With a
    hardware divide or sqrt reused on the main path this count was over 40."""
    p = tj.Params.paper(lam=np.full(4096, 1e-5)).broadcast()
    assert _entry_fusions(tj.growth_rate.lower(p).compile().as_text()) <= 8
    assert _entry_fusions(tj.eigenvalues.lower(p).compile().as_text()) <= 10


def test_kernel_jit_at_top_level_and_under_transformations():
    f = kernel_jit(lambda x: jnp.sin(x) * 2.0)
    x = jnp.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(f(x), 2 * np.sin(np.asarray(x)))
    np.testing.assert_allclose(jax.jit(lambda y: f(y) + 1.0)(x), 2 * np.sin(np.asarray(x)) + 1.0)
    np.testing.assert_allclose(jax.vmap(jax.grad(lambda y: f(y)))(x), 2 * np.cos(np.asarray(x)))
    assert "HloModule" in f.lower(x).compile().as_text()


@pytest.mark.slow
def test_first_stage_programs_keep_their_temporaries_small():
    """The top-level kernels run the main path alone first (split.two_stage): its
    program's temporaries are the slow and fast factors (32 B per point), not the
    guard's working memory, which XLA:CPU would otherwise allocate (and the operating
    system map and zero) at every call."""
    from tetherjax._spectrum import quartic

    n = 4096
    p = tj.Params.paper(lam=np.full(n, 1e-5)).broadcast()
    first = quartic._eigenvalues_first_only.lower(p).compile().memory_analysis().temp_size_in_bytes
    guarded = quartic._eigenvalues.lower(p).compile().memory_analysis().temp_size_in_bytes
    assert first <= 40 * n < 3 * 40 * n <= guarded
    assert quartic._growth_rate_first.lower(p).compile().memory_analysis().temp_size_in_bytes <= 2 * n


_INTERLEAVE_SCRIPT = r"""
import json, os, sys
import numpy as np
if sys.argv[2] == "started":
    import jax, jax.numpy as jnp
    jnp.ones(1).block_until_ready()
import tetherjax as tj
from tetherjax._numerics.compilation import interleaving
sys.path.insert(0, sys.argv[1])
from tests.domain import random_params
p = random_params(np.random.default_rng(3), 3001, near_edge=True)
out = {k: np.asarray(f(p)).tobytes().hex() for k, f in (("g", tj.growth_rate), ("e", tj.eigenvalues), ("s", tj.is_stable))}
print(json.dumps({"state": interleaving(), "flags": os.environ.get("XLA_FLAGS", ""), **out}))
"""


@pytest.mark.slow
def test_interleaving_is_requested_before_jax_starts_and_changes_no_bit():
    """``import tetherjax`` adds LLVM's vector interleaving to XLA_FLAGS when JAX has
    not started its backend (and the user has not opted out or set LLVM options of
    their own); the kernels' results are the same bits with it and without."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    base = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "TETHERJAX_XLA_TUNING")}

    def run(mode="fresh", **env):
        out = subprocess.run([sys.executable, "-c", _INTERLEAVE_SCRIPT, root, mode], capture_output=True, text=True,
                             env={**base, "TETHERJAX_CACHE_DIR": "off", **env}, timeout=600)
        assert out.returncode == 0, out.stderr[-2000:]
        return json.loads(out.stdout.strip().splitlines()[-1])

    on, off, late = run(), run(TETHERJAX_XLA_TUNING="0"), run("started")
    assert on["state"].startswith("on") and "-force-vector-interleave=4" in on["flags"]
    assert off["state"].startswith("off") and "interleave" not in off["flags"]
    assert late["state"].startswith("not applied") and "interleave" not in late["flags"]
    own = run(XLA_FLAGS="--xla_backend_extra_options=-force-vector-interleave=2")
    assert own["state"].startswith("left to the user") and own["flags"].count("interleave") == 1
    for key in ("g", "e", "s"):
        assert on[key] == off[key] == late[key] == own[key]


def _main_path_passes(compiled_text: str, n_fields: int = 7) -> int:
    """Entry fusions that read every field: passes that compute the steady state."""
    entry = compiled_text[compiled_text.index("\nENTRY"):]
    entry = entry[: entry.index("\n}")]
    params = set(re.findall(r"(%\S+) = f64\[\d+\]\{0\} parameter\(", entry))
    count = 0
    for line in entry.splitlines():
        if " fusion(" in line:
            operands = set(re.findall(r"%[\w.\-]+", line.split(" fusion(", 1)[1].split("), kind=")[0]))
            count += len(operands & params) >= n_fields
    return count


def test_main_path_is_computed_once_per_program():
    """One pass computes the steady state and the split: a second one (two fusions
    each recomputing the whole main path, as when a complex result was materialised
    part by part) doubles the time."""
    from tetherjax._spectrum import quartic

    p = tj.Params.paper(lam=np.full(4096, 1e-5)).broadcast()
    for program in (quartic._growth_rate_first, quartic._eigenvalues_first_only, quartic._least_stable_mode_first):
        assert _main_path_passes(program.lower(p).compile().as_text()) == 1, program
