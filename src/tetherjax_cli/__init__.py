"""The ``tetherjax`` console script's launcher: what must happen before Python
imports the ``tetherjax`` package (and, with it, JAX, a second or two).

* SIGTERM from the very first instruction: one arriving while the package and JAX
  load ends the process with one line and status 143 (nothing has been written then);
  ``tetherjax._cli.main.main`` installs its own handler as soon as it runs.
* The command line is parsed first (:mod:`tetherjax_cli.parser` imports neither the
  package nor JAX): ``--help`` and an argument error answer in a fraction of a second,
  not after the seconds that loading JAX takes.
* XLA's own C++ log lines (``TF_CPP_MIN_LOG_LEVEL``, read when XLA first logs) stay
  off the user's terminal: messages such as "Very slow compile?" or "Algebraic
  simplifier is likely stuck" are for XLA's developers.  ``--verbose`` anywhere on
  the command line, or a ``TF_CPP_MIN_LOG_LEVEL`` the user set, leaves them on.

This module imports nothing of tetherjax's at module level, so that it stays a few
microseconds' work."""

from __future__ import annotations

import os
import signal
import sys

QUIET_XLA_LEVEL = "3"
"""TF_CPP_MIN_LOG_LEVEL: 0 info, 1 warnings, 2 errors, 3 fatal only."""


def _terminated_while_starting(signum, frame):  # pragma: no cover - timing dependent
    sys.stderr.write("tetherjax: terminated (SIGTERM) while starting; nothing was written\n")
    sys.stderr.flush()
    os._exit(143)


def quiet_xla(argv: list[str]) -> None:
    """Keep XLA's internal logging off the terminal unless asked for (above)."""
    if "--verbose" not in argv:
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", QUIET_XLA_LEVEL)


def main() -> int:
    """The console script: SIGTERM handled and XLA quiet before anything loads, the
    command line parsed (``--verbose`` removed; a bad one exits 2 here), then
    ``tetherjax._cli.main.main`` runs the command."""
    signal.signal(signal.SIGTERM, _terminated_while_starting)
    quiet_xla(sys.argv[1:])
    sys.argv = [a for a in sys.argv if a != "--verbose"]
    from .parser import build_parser

    parsed = build_parser().parse_args(sys.argv[1:])
    from tetherjax._cli.main import main as run

    return run(parsed=parsed)
