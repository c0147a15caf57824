"""What a long command is doing, on a terminal: a status line for each stage of the
work (with the time it has taken so far, refreshed twice a second, so that a stage
spent compiling or inside one large XLA call still shows that it is alive), and a
bar with a rate and an ETA where the work comes in countable steps (samples, curve
points, blocks).

Shown only where stderr is a terminal and ``quiet`` is False: piped or logged output
stays clean (the final summary, printed by the command, is all it gets).  Stage
lines are cleared when their stage ends; bars stay, so that a finished run shows
what it did.  tqdm draws both.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Iterator
from typing import Any

REFRESH_S = 0.5
"""How often a stage line's elapsed time is redrawn."""


def shown(quiet: bool = False, stream: Any = None) -> bool:
    """Whether progress is drawn: not ``quiet`` and ``stream`` (default stderr) is a
    terminal."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return not quiet and bool(isatty and isatty())


class Progress:
    """The progress of one command, ``name`` (e.g. ``"risk"``)::

        progress = Progress("risk", quiet=args.quiet)
        with progress.stage("sampling 1,000,000 inputs (compiling first)"):
            result = run(...)
        for v in progress.bar(values, "curve", unit="pt"):
            ...
    """

    def __init__(self, name: str, quiet: bool = False, stream: Any = None):
        self.name = name
        self.stream = sys.stderr if stream is None else stream
        self.enabled = shown(quiet, self.stream)

    @contextlib.contextmanager
    def stage(self, text: str) -> Iterator[None]:
        """A status line ``NAME: TEXT … 12s`` while the block runs."""
        if not self.enabled:
            yield
            return
        from tqdm.auto import tqdm

        line = tqdm(total=None, desc=f"{self.name}: {text}", bar_format="{desc} … {elapsed}",
                    file=self.stream, leave=False, dynamic_ncols=True)
        stop = threading.Event()

        def tick() -> None:
            while not stop.wait(REFRESH_S):
                line.refresh()

        ticker = threading.Thread(target=tick, name="tetherjax-progress", daemon=True)
        ticker.start()
        try:
            yield
        finally:
            stop.set()
            ticker.join()
            line.close()

    def bar(self, iterable: Any = None, what: str = "", *, total: int | None = None,
            unit: str = "it", initial: int = 0, first: str = ""):
        """A tqdm bar over ``iterable`` (or ``total`` steps, updated by the caller),
        labelled ``NAME: WHAT``; a plain pass-through when progress is not shown.

        ``first`` labels the wait for the first step (e.g. ``"compiling"``: the first
        chunk of a sweep waits for XLA), with the elapsed time redrawn meanwhile, so
        the bar does not sit at 0 % looking stuck and then jump."""
        from tqdm.auto import tqdm

        label = f"{self.name}: {what}" if what else self.name
        bar = tqdm(iterable, total=total, initial=initial,
                   desc=f"{label} ({first})" if first and self.enabled else label,
                   unit=unit, unit_scale=True, file=self.stream, disable=not self.enabled,
                   leave=True, dynamic_ncols=True, delay=0.0)
        if first and self.enabled:
            _relabel_on_first_step(bar, label)
        return bar


def _relabel_on_first_step(bar, label: str) -> None:
    """Redraw ``bar`` every :data:`REFRESH_S` until its first update, which drops the
    waiting label."""
    stop = threading.Event()
    update, close = bar.update, bar.close

    def tick() -> None:
        while not stop.wait(REFRESH_S):
            bar.refresh()

    def first_update(n=1):
        stop.set()
        bar.set_description(label, refresh=False)
        bar.update, bar.close = update, close
        return update(n)

    def closing():
        stop.set()
        return close()

    bar.update, bar.close = first_update, closing
    threading.Thread(target=tick, name="tetherjax-progress", daemon=True).start()
