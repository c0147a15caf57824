"""The Examples in the public API's docstrings run and print what they say (doctest,
as in the API reference), and every public function and class of ``tetherjax``
(``tetherjax.__all__``) and ``tetherjax.models`` has one.

Each docstring's examples run in a fresh namespace, as a reader would paste them into
a fresh interpreter: they import what they use, public names only.  Output that
depends on the last bits is printed rounded, so that it is the same on every CPU."""

from __future__ import annotations

import doctest
import inspect

import pytest

import tetherjax as tj
import tetherjax.models

OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def public_objects() -> dict[str, object]:
    """{qualified name: object} of every public function and class."""
    out = {f"tetherjax.{n}": getattr(tj, n) for n in tj.__all__}
    return {n: o for n, o in out.items() if inspect.isclass(o) or callable(o)}


def doctests() -> list[doctest.DocTest]:
    finder = doctest.DocTestFinder(recurse=True, exclude_empty=True)
    seen, tests = set(), []
    targets = [*public_objects().items(), ("tetherjax.models", tetherjax.models)]
    for name, obj in targets:
        for test in finder.find(obj, name, module=False, globs={}):
            key = test.docstring
            if test.examples and key not in seen and test.name.split(".")[-1][:1] != "_":
                seen.add(key)
                tests.append(test)
    return tests


TESTS = doctests()


def test_every_public_function_and_class_has_a_checked_example():
    documented = {t.name for t in TESTS}
    missing = [n for n in public_objects() if n not in documented]
    assert not missing, f"no Examples section with a doctest: {missing}"
    assert "tetherjax.models" in documented


def test_functions_document_their_arguments_and_what_they_return():
    lacking = []
    for name, obj in public_objects().items():
        if inspect.isclass(obj):
            continue
        doc = inspect.getdoc(obj) or ""
        if inspect.signature(obj).parameters and "\nArgs:" not in doc:
            lacking.append(f"{name}: Args")
        if "\nReturns:" not in doc:
            lacking.append(f"{name}: Returns")
    assert not lacking, lacking


def test_examples_use_only_the_public_api():
    private = [t.name for t in TESTS
               if any("tetherjax._" in e.source or "docs_support" in e.source for e in t.examples)]
    assert not private, private


@pytest.mark.parametrize("test", TESTS, ids=lambda t: t.name)
def test_docstring_example(test):
    runner = doctest.DocTestRunner(optionflags=OPTIONS)
    test.globs = {"__name__": "__main__"}
    output = []
    result = runner.run(test, out=output.append, clear_globs=True)
    assert result.failed == 0, "".join(output)
