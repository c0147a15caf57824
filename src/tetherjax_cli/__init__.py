"""The ``tetherjax`` console script's launcher: what must happen before Python
imports the ``tetherjax`` package (and, with it, JAX, a second or two).

* SIGTERM from the very first instruction: one arriving while the package and JAX
  load ends the process with one line and status 143 (nothing has been written then);
  ``tetherjax._cli.main.main`` installs its own handler as soon as it runs.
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
    """The console script: SIGTERM handled and XLA quiet before anything loads, then
    ``tetherjax._cli.main.main`` on the command line (``--verbose`` removed)."""
    signal.signal(signal.SIGTERM, _terminated_while_starting)
    quiet_xla(sys.argv[1:])
    sys.argv = [a for a in sys.argv if a != "--verbose"]
    from tetherjax._cli.main import main as run

    return run()
