"""The code a reader sees on the documentation pages runs when copied into a fresh
venv: no visible block imports a private module of tetherjax or the site's own build
helpers (``docs/support``).  Hidden blocks (markdown-exec's ``exec="on"`` without
``source``) may, since they only render figures and tables onto the page."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = sorted((ROOT / "docs").rglob("*.md")) + [ROOT / "README.md"]
FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})(?P<info>[^\n`]*)\n(?P<body>.*?)^(?P=indent)(?P=fence)[ \t]*$",
                   re.M | re.S)
SNIPPET = re.compile(r'^[ \t]*--8<--[ \t]+"([^"]+)"[ \t]*$', re.M)
PRIVATE = re.compile(r"\b(?:tetherjax\._\w+|docs_support|docs\.support|api_topics|griffe_public_names)\b")


def blocks(page: Path):
    """(first line, info string, visible?, text as the reader sees it) of each fenced block."""
    text = page.read_text(encoding="utf-8")
    for m in FENCE.finditer(text):
        info, body = m.group("info").strip(), m.group("body")
        executed = re.search(r'\bexec="(?:on|1|true)"', info) is not None
        visible = not executed or re.search(r"\bsource=\"", info) is not None
        # pymdownx.snippets includes a file: the reader sees the file's text
        body = SNIPPET.sub(lambda s: (ROOT / s.group(1)).read_text(encoding="utf-8"), body)
        yield text[: m.start()].count("\n") + 1, info, visible, body


def test_the_page_reader_finds_visible_and_hidden_blocks():
    shown = {(info, visible) for _, info, visible, _ in blocks(ROOT / "docs" / "maps.md")}
    assert ('python exec="on" session="maps" source="block"', True) in shown
    assert ('python exec="on" session="maps" html="1"', False) in shown
    assert ("bash", True) in shown


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_visible_code_block_imports_a_private_module_or_docs_support(page):
    bad = [f"{page.relative_to(ROOT)}:{line}: {PRIVATE.search(body).group(0)}"
           for line, _, visible, body in blocks(page) if visible and PRIVATE.search(body)]
    assert not bad, "visible code a reader cannot run outside this repository:\n" + "\n".join(bad)
