"""Progress on a terminal (tetherjax._output.progress): stage lines that keep ticking,
bars that say what they wait for, and nothing at all when piped or quiet."""

from __future__ import annotations

import io
import time

from tetherjax._output.progress import REFRESH_S, Progress, shown


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_nothing_is_drawn_when_piped_or_quiet():
    assert not shown(False, io.StringIO()) and not shown(True, Terminal()) and shown(False, Terminal())
    for stream, quiet in ((io.StringIO(), False), (Terminal(), True)):
        progress = Progress("risk", quiet=quiet, stream=stream)
        with progress.stage("classifying"):
            pass
        assert list(progress.bar(range(3), "curve")) == [0, 1, 2]
        assert stream.getvalue() == ""


def test_a_stage_line_keeps_ticking_while_its_block_runs():
    term = Terminal()
    with Progress("criticality", stream=term).stage("l1 on λ*"):
        time.sleep(3.5 * REFRESH_S)
    text = term.getvalue()
    assert "criticality: l1 on λ*" in text
    assert text.count("criticality: l1 on λ*") >= 3  # redrawn, not drawn once


def test_a_bar_says_what_it_waits_for_until_the_first_step():
    term = Terminal()
    bar = Progress("sweep", stream=term).bar(total=10, unit="pt", first="compiling")
    time.sleep(2.5 * REFRESH_S)
    assert "sweep (compiling)" in term.getvalue()
    bar.update(10)
    bar.close()
    last = term.getvalue().split("\r")[-1]
    assert "compiling" not in last and "100%" in last
