"""Command-line interface: ``tetherjax <command> ...``.

Each command lives in its own ``_cmd_*.py`` module exposing ``register(subparsers)``;
heavy imports (matplotlib, xarray) happen inside the commands, so ``tetherjax --help``
stays fast.  Errors the user can fix (bad parameters, bad files) are reported as one
line on stderr with exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys

COMMAND_MODULES = (
    "tetherjax._cli.paper",  # paper, point
    "tetherjax._cli.boundary",  # boundary
    "tetherjax._cli.sweep",  # sweep
    "tetherjax._cli.simulate",  # simulate
    "tetherjax._cli.criticality",  # criticality
    "tetherjax._cli.system",  # system
    "tetherjax._cli.verify",  # verify (issue 11)
    "tetherjax._cli.model_boundary",  # model-boundary (any tetherjax.Model)
    "tetherjax._cli.risk",  # risk (issue 14)
)


class _Parser(argparse.ArgumentParser):
    """argparse that also reads "-2e-9" as a negative number, not as an option, so
    that a negative value reaches the physical checks and their message."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$")


class CLIError(Exception):
    """An error in the user's input, reported without a traceback."""


def add_param_args(parser: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
    """Add ``--lam --ea-m --rho-cds-m --radius --omega --omega-earth --l0`` (defaults:
    the Note's numeric example) to a command, except the fields in ``skip``."""
    from .._model.params import FIELDS, LONG_NAMES, PAPER, UNITS

    group = parser.add_argument_group("system parameters (default: the Note's example)")
    for name in FIELDS:
        if name in skip:
            continue
        group.add_argument(
            "--" + name.replace("_", "-"),
            dest=name,
            type=float,
            default=PAPER[name],
            metavar="VALUE",
            help=f"{LONG_NAMES[name]} ({UNITS[name]}; default {PAPER[name]:g})",
        )


def params_from_args(args: argparse.Namespace, **overrides: float):
    """Scalar, validated :class:`Params` from the flags of :func:`add_param_args`;
    a non-physical value raises ParameterError naming it."""
    from .._model.params import FIELDS, PAPER, Params

    values = {f: float(getattr(args, f, PAPER[f])) for f in FIELDS}
    values.update(overrides)
    return Params(**values)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = _Parser(
        prog="tetherjax",
        description="In-plane stability of a tethered subsatellite (Onoda & Watanabe).",
    )
    parser.add_argument("--version", action="version", version=f"tetherjax {__version__}")
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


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


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``, as the console
    script does); returns the exit status."""
    import os

    from .._model.params import ParameterError

    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for a supervised child
    _enable_compilation_cache()
    previous = _handle_sigterm()
    try:
        result = args.func(args)
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
    except (CLIError, ParameterError, ValueError, FileNotFoundError, OSError) as exc:
        print(f"tetherjax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as exc:
        # Everything written so far is consistent (markers and outputs are renamed
        # into place): a store sweep resumes where it stopped.
        _quiet_asyncio()
        terminated = isinstance(exc, Terminated)
        what = "terminated (SIGTERM)" if terminated else "interrupted"
        hint = "; run the same command again to resume the store" if getattr(args, "store", None) else ""
        print(f"tetherjax {args.command}: {what}{hint}", file=sys.stderr)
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
    finally:
        _restore_sigterm(previous)
    return int(result or 0)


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
