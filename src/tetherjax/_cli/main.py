"""Command-line interface: ``tetherjax <command> ...``.

Each command lives in its own module of ``tetherjax._cli`` exposing ``register(subparsers)``;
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
    that a negative value reaches the physical checks and their message; reports a
    usage error as one line, and an unknown option with the nearest known one
    ("did you mean --lam?"; Python 3.11's argparse suggests nothing)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$")

    def parse_args(self, args=None, namespace=None):
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:
            # Name the command's own options: the unknown flag was given to it.
            parser = self._command_parser(namespace) or self
            parser.error(f"unrecognized arguments: {' '.join(extras)}"
                         + parser._suggestions(extras))
        return namespace

    def _command_parser(self, namespace) -> "argparse.ArgumentParser | None":
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                return action.choices.get(getattr(namespace, action.dest, None))
        return None

    def _suggestions(self, extras: list[str]) -> str:
        from .._files.reader import suggestion

        known = [s for a in self._actions for s in a.option_strings if s.startswith("--")]
        hints = []
        for word in extras:
            flag = word.split("=", 1)[0]
            if flag.startswith("--"):
                hint = suggestion(flag, known)
                if hint:
                    hints.append(f"{flag}: {hint.strip(' ()')}")
        return f" ({'; '.join(hints)})" if hints else ""

    def error(self, message: str):
        """One line, exit status 2 (argparse's own adds the usage); a misspelled
        command or choice gets the nearest valid one."""
        wrong = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message)
        if wrong:
            from .._files.reader import suggestion

            message += suggestion(wrong.group(1), re.findall(r"'([^']*)'", wrong.group(2)))
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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
    parser.add_argument("--verbose", action="store_true",
                        help="show XLA's own log lines (compiler warnings; hidden by default), "
                             "anywhere on the command line")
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
    script does); returns the exit status.

    SIGTERM is handled from the first statement on: one arriving while the parser is
    built (which imports the commands), the compilation cache is set up or JAX's
    backend starts ends with one line and status 143, like one during the command.
    The arguments are parsed before the cache or any backend is touched.  (Python
    imports the package, and with it JAX, before ``main`` can run: a SIGTERM in that
    first second or two still has its default effect, and nothing was written.)"""
    previous = _handle_sigterm()
    command = next((a for a in (sys.argv[1:] if argv is None else argv)
                    if not a.startswith("-")), "")
    args = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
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

    try:
        result = args.func(args)
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
    except (CLIError, ParameterError, ValueError, FileNotFoundError, OSError) as exc:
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
