"""The API reference pages (docs/reference/api/): every public name is on exactly one
topic page, and the docstring rewriting the site applies leaves no reST role and no
private module name in any public docstring."""

from __future__ import annotations

import inspect
import re
import sys
from pathlib import Path

import pytest

import tetherjax as tj

SUPPORT = Path(__file__).resolve().parent.parent / "docs" / "support"
pytest.importorskip("griffe")
sys.path.insert(0, str(SUPPORT))
import api_topics  # noqa: E402
import docs_support  # noqa: E402
import griffe_public_names as gpn  # noqa: E402

ROLE = re.compile(r":(?:func|class|data|mod|meth|attr|exc|obj):`")


def test_every_public_name_is_on_one_topic_page():
    by_topic = api_topics.names_by_topic()
    placed = [n for names in by_topic.values() for n in names]
    assert sorted(placed) == sorted(docs_support.public_names())
    assert len(placed) == len(set(placed))
    for slug in api_topics.TOPICS:
        page = SUPPORT.parent / "reference" / "api" / f"{slug}.md"
        assert f"<!-- api-reference: {slug} -->" in page.read_text(encoding="utf-8")


def test_an_unclaimed_module_stops_the_build(monkeypatch):
    monkeypatch.setattr(api_topics, "defining_module", lambda name: "tetherjax._nowhere")
    with pytest.raises(LookupError, match="on no API page"):
        api_topics.topic_of("find_boundary")


@pytest.mark.parametrize("text, expected", [
    (":func:`~tetherjax.find_boundary`", "[`find_boundary`][tetherjax.find_boundary]"),
    (":func:`find_boundary`", "[`find_boundary`][tetherjax.find_boundary]"),
    (":func:`.lyapunov.hopf_coefficients`", "[`hopf_coefficients`][tetherjax.hopf_coefficients]"),
    (":func:`tetherjax._criticality.model.criticality`", "[`criticality`][tetherjax.criticality]"),
    (":class:`xarray.Dataset`", "`xarray.Dataset`"),
    (":func:`with_guard`", "`with_guard`"),
    ("in ``tetherjax._physics.table``.", "in `table`."),
    ("see tetherjax._sweep.store.verify_store", "see tetherjax.verify_store"),
])
def test_roles_and_private_paths_are_rewritten(text, expected):
    assert gpn.rewrite(text) == expected


def test_no_public_docstring_keeps_a_role_or_a_private_name():
    public = gpn.public_names()
    for name in docs_support.public_names():
        obj = getattr(tj, name)
        doc = inspect.getdoc(obj) if (inspect.isclass(obj) or callable(obj)) else None
        if not doc:
            continue
        out = gpn.rewrite(doc, public)
        assert not ROLE.search(out), (name, ROLE.search(out))
        assert "tetherjax._" not in out, name
