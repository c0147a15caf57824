"""How the elementwise kernels are compiled: 512-bit vectors and interleaved loops.

XLA:CPU emits 256-bit vector code by default even where the processor has AVX-512;
``xla_cpu_prefer_vector_width=512`` doubles the lanes of the kernels' single fusion
(measured in benchmarks/README.md: growth_rate 40 → 26 ms at 10⁶ points on 2 cores,
the same bits).  XLA accepts compiler options only on the outermost ``jit``, so a
kernel called inside someone else's ``jit``, ``vmap`` or ``grad`` is traced as a plain
``jax.jit`` (the caller's compilation decides), and at the top level it is compiled
with the options.  On other backends no option is passed.

Interleaving.  A kernel's fusion is one long chain of dependent Newton iterations
(~1200 operations per point for ``growth_rate``), and LLVM's loop vectoriser runs one
vector of points at a time through it: the processor waits on the chain's latency,
not on its arithmetic units.  LLVM's ``-force-vector-interleave=4`` makes each loop
iteration carry four independent vectors, which the out-of-order core overlaps
(measured: growth_rate 22 → 11 ms at 10⁶ points on 2 cores, is_stable 5.3 → 3.9 ms;
every kernel's bits unchanged — interleaving reorders independent points, never the
operations of one).  XLA takes LLVM options only from the process's ``XLA_FLAGS``
(``--xla_backend_extra_options``), read when JAX starts its backend, so
:func:`request_interleaving` — run by ``import tetherjax`` — adds the option there if
JAX has not started yet, the user has not set ``xla_backend_extra_options`` already,
and ``TETHERJAX_XLA_TUNING`` is not ``0``.  It applies to every XLA:CPU loop compiled
in the process (results unchanged, loops up to 4x unrolled); :func:`interleaving`
says whether it took effect.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Any

import jax

LLVM_INTERLEAVE = "-force-vector-interleave=4"
"""The LLVM option :func:`request_interleaving` adds (4 independent vectors per loop
iteration: 11.0 ms for growth_rate against 14.1 ms with 2 and 11.8 ms with 8)."""

_interleaving = "not requested"


def request_interleaving() -> str:
    """Ask XLA for interleaved vector loops (see the module docstring) if it can still
    be done; returns :func:`interleaving`'s answer."""
    global _interleaving
    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("TETHERJAX_XLA_TUNING", "1").strip().lower() in ("0", "off", "false", "no"):
        _interleaving = "off (TETHERJAX_XLA_TUNING=0)"
    elif "xla_backend_extra_options" in flags:
        _interleaving = "left to the user's XLA_FLAGS (xla_backend_extra_options is set)"
    elif xla_bridge.backends_are_initialized():
        _interleaving = "not applied: JAX had started its backend before tetherjax was imported"
    else:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_extra_options={LLVM_INTERLEAVE}".strip()
        _interleaving = f"on ({LLVM_INTERLEAVE})"
    return _interleaving


def interleaving() -> str:
    """Whether the kernels' loops are interleaved in this process, and if not, why.

    Returns:
        One of: "on (-force-vector-interleave=4)" where ``import tetherjax`` asked
            XLA:CPU for interleaved vector loops before JAX started its backend;
            "off (TETHERJAX_XLA_TUNING=0)"; "left to the user's XLA_FLAGS ..." where
            ``xla_backend_extra_options`` was set already; "not applied: JAX had
            started its backend ..." where JAX ran before ``import tetherjax``;
            "not requested" where :func:`request_interleaving` never ran.

    Examples:
        >>> import tetherjax as tj
        >>> tj.loop_interleaving().split()[0] in ("on", "off", "left", "not")
        True
    """
    return _interleaving


CPU_COMPILER_OPTIONS: dict[str, Any] = {"xla_cpu_prefer_vector_width": 512}
"""XLA options for the kernels on the CPU backend."""


def compiler_options() -> dict[str, Any]:
    """The options for a top-level compilation on the default backend."""
    return dict(CPU_COMPILER_OPTIONS) if jax.default_backend() == "cpu" else {}


def traced(tree: Any) -> bool:
    """Whether any leaf of ``tree`` is a tracer (the call is under jit, vmap or grad)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(tree))


def kernel_jit(fn: Callable[..., Any] | None = None, **jit_kwargs: Any) -> Any:
    """``jax.jit(fn, **jit_kwargs)``, compiled with :func:`compiler_options` when
    called at the top level (not under another transformation).  ``.lower`` is that
    of the top-level version.  Usable as ``@kernel_jit`` or
    ``@kernel_jit(static_argnames=...)``."""
    if fn is None:
        return functools.partial(kernel_jit, **jit_kwargs)
    plain = jax.jit(fn, **jit_kwargs)

    @functools.cache
    def tuned():
        return jax.jit(fn, compiler_options=compiler_options() or None, **jit_kwargs)

    @functools.wraps(fn)
    def call(*args: Any, **kwargs: Any) -> Any:
        if traced((args, kwargs)):
            return plain(*args, **kwargs)
        return tuned()(*args, **kwargs)

    call.lower = lambda *a, **k: tuned().lower(*a, **k)  # type: ignore[attr-defined]
    return call


__all__ = [
    "CPU_COMPILER_OPTIONS",
    "LLVM_INTERLEAVE",
    "compiler_options",
    "interleaving",
    "kernel_jit",
    "request_interleaving",
    "traced",
]
