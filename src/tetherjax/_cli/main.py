"""Command-line interface: ``tetherjax <command> ...``.

The arguments of every command are defined in ``tetherjax_cli.parser``, which imports
neither this package nor JAX: the console script parses the command line (and refuses
a bad one) before anything heavy loads.  Each command runs in its own module of
``tetherjax._cli``, whose heavy imports (matplotlib, xarray) happen inside it.  Errors
the user can fix (bad parameters, bad files) are reported as one line on stderr with
exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import sys

from tetherjax_cli.parser import add_param_args as add_param_args  # noqa: F401  (the commands')
from tetherjax_cli.parser import build_parser as build_parser
from tetherjax_cli.parser import resolve


class CLIError(Exception):
    """An error in the user's input, reported without a traceback."""


def params_from_args(args: argparse.Namespace, **overrides: float):
    """Scalar, validated :class:`Params` from the flags of :func:`add_param_args`;
    a non-physical value raises ParameterError naming it."""
    from .._model.params import FIELDS, PAPER, Params

    values = {f: float(getattr(args, f, PAPER[f])) for f in FIELDS}
    values.update(overrides)
    return Params(**values)


def _enable_compilation_cache() -> None:
    """Keep compiled kernels on disk between CLI runs (JAX's persistent compilation
    cache), so that a second ``tetherjax point`` skips XLA compilation.  The folder is
    $TETHERJAX_CACHE_DIR, else $XDG_CACHE_HOME/tetherjax, else ~/.cache/tetherjax;
    TETHERJAX_CACHE_DIR=off disables it."""
    import os
    from pathlib import Path

    import jax

    folder = os.environ.get("TETHERJAX_CACHE_DIR")
    if folder == "off":
        return
    if not folder:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        folder = str(Path(base) / "tetherjax" / "jax")
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def main(argv: list[str] | None = None, parsed: argparse.Namespace | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``, as the console
    script does); returns the exit status.  ``parsed``: ``argv`` already parsed by
    ``tetherjax_cli.parser.build_parser`` (the console script parses before it imports
    this package, so that a bad argument is refused before JAX loads).

    SIGTERM is handled from the first statement on: one arriving while the compilation
    cache is set up or JAX's backend starts ends with one line and status 143, like one
    during the command.  The arguments are parsed before the cache or any backend is
    touched.  (The console script's launcher handles a SIGTERM that arrives while
    Python imports the package: nothing has been written then.)"""
    previous = _handle_sigterm()
    command = next((a for a in (sys.argv[1:] if argv is None else argv)
                    if not a.startswith("-")), "")
    args = None
    try:
        args = parsed if parsed is not None else build_parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # for a supervised child
        command = args.command
        _enable_compilation_cache()
        return _run(args)
    except (KeyboardInterrupt, Terminated) as exc:
        return _stopped(exc, argv, command, getattr(args, "store", None))
    finally:
        _restore_sigterm(previous)


def _run(args: argparse.Namespace) -> int:
    from .._model.params import ParameterError
    from .._cluster.client import ClusterError, DaskMissing

    try:
        func = resolve(args.func) if isinstance(args.func, str) else args.func
        result = func(args)
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
    except (CLIError, ParameterError, ValueError, FileNotFoundError, OSError, ClusterError,
            DaskMissing) as exc:
        print(f"tetherjax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return int(result or 0)


def _stopped(exc: BaseException, argv, command: str, store) -> int:
    """One line for Ctrl-C or SIGTERM; 130 or 143."""
    import os

    # Everything written so far is consistent (markers and outputs are renamed
    # into place): a store sweep resumes where it stopped.
    _quiet_asyncio()
    terminated = isinstance(exc, Terminated)
    what = "terminated (SIGTERM)" if terminated else "interrupted"
    hint = "; run the same command again to resume the store" if store else ""
    print(f"tetherjax{' ' + command if command else ''}: {what}{hint}", file=sys.stderr)
    code = 143 if terminated else 130
    if argv is None:
        # The command line (not a caller of main([...])): leave at once.  An
        # interpreter shutdown would first let Zarr's I/O threads and their
        # closed event loop print tracebacks ("Event loop is closed") after
        # the one line; everything is already consistent on disk.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM, so that it unwinds like Ctrl-C."""


def _handle_sigterm():
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def raise_terminated(signum, frame):
        raise Terminated()

    return signal.signal(signal.SIGTERM, raise_terminated)


def _restore_sigterm(previous) -> None:
    import signal

    if previous is not None:
        signal.signal(signal.SIGTERM, previous)


def _quiet_asyncio() -> None:
    """Zarr runs its I/O on an asyncio loop in a thread; interrupted, its pending
    tasks are destroyed at exit with "Task was destroyed but it is pending!" on the
    asyncio logger.  After an interruption that is noise: silence it."""
    import logging

    logging.getLogger("asyncio").setLevel(logging.CRITICAL + 1)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
