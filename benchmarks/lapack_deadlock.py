"""Minimal reproduction, without tetherjax, of the deadlock of jaxlib's batched LAPACK
kernels on the CPU (issue 27.15; the report for upstream is in the closing note).

Two independent batched LU factorisations in one jitted program (here through
``jnp.linalg.det`` of 4 x 4 matrices) run at the same time on XLA:CPU's intra-op
thread pool.  Each ``lapack_dgetrf_ffi`` splits its batch with ``ParallelBatchMap``,
queues the pieces on the same pool and blocks its pool thread in
``BlockingCounter::Wait``; with as many concurrent calls as pool threads (2 on a
2-core machine) no thread is left to run the queued pieces, and the program never
ends (0 % CPU, the main thread in ``BlockUntilReady``).

    python benchmarks/lapack_deadlock.py [--batch 100000] [--calls 2] [--trials 50] [--timeout 120]

Runs the program ``--trials`` times in a child process under a watchdog and prints
how often it finished; a hang is usually met within a few trials on 2 cores
(jax/jaxlib 0.10.2).  ``--jnp`` runs the same program with tetherjax's LAPACK-free
determinant instead (the fix), which cannot block.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

CHILD = """
import sys, time
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
batch, calls, trials, ours = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
if ours:
    from tetherjax._numerics.linear_solve import det
else:
    det = jnp.linalg.det

@jax.jit
def program(a):
    # `calls` independent batched LU factorisations (lapack_dgetrf_ffi) in one program.
    return [det(a * (i + 1.0)) for i in range(calls)]

a = jax.random.normal(jax.random.PRNGKey(0), (batch, 4, 4))
for trial in range(trials):
    jax.block_until_ready(program(a))
    print(trial, flush=True)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=100_000)
    ap.add_argument("--calls", type=int, default=2)
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--jnp", action="store_true", help="use tetherjax's LAPACK-free det")
    args = ap.parse_args()
    cmd = [sys.executable, "-c", CHILD, str(args.batch), str(args.calls), str(args.trials), "1" if args.jnp else "0"]
    start = time.monotonic()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        out, _ = child.communicate(timeout=args.timeout)
        done = len(out.split())
        print(f"{done} of {args.trials} runs finished in {time.monotonic() - start:.1f} s (exit {child.returncode})")
        return 0 if done == args.trials else 1
    except subprocess.TimeoutExpired:
        child.kill()
        out, _ = child.communicate()
        done = len(out.split())
        print(f"HANG: {done} of {args.trials} runs finished, then no progress until the {args.timeout:.0f} s "
              f"watchdog (jax {_version()}): deadlocked in the batched LAPACK kernels")
        return 1


def _version() -> str:
    import jax
    import jaxlib

    return f"{jax.__version__}/jaxlib {jaxlib.__version__}"


if __name__ == "__main__":
    sys.exit(main())
