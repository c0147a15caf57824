"""The file schemas (sweep files, risk files) shipped inside the package, so that the
installed tool documents itself (``tetherjax sweep --schema``, ``tetherjax risk
--schema``) and the documentation site shows the same text."""

from __future__ import annotations

from importlib import resources

_SCHEMAS = {"sweep": ("tetherjax._sweep", "schema.md"), "risk": ("tetherjax._risk", "schema.md")}


def schema_text(kind: str) -> str:
    """The Markdown schema of ``kind`` ("sweep" or "risk") files."""
    package, name = _SCHEMAS[kind]
    return resources.files(package).joinpath(name).read_text(encoding="utf-8")
