"""The package layout: no import cycles, and the kernels stay free of the shell.

The import graph is read from the source (every ``import`` statement, at module level
or inside a function, since a lazy import is still a dependency) and searched for
strongly connected components (Tarjan).  The same walker is shown to find a cycle in a
small package written for the purpose, so the test can fail.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

import tetherjax

ROOT = Path(tetherjax.__file__).parent


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_type_checking(node: ast.AST) -> bool:
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Name)
            and node.test.id == "TYPE_CHECKING")


def import_graph(root: Path) -> dict[str, set[str]]:
    """{module: modules of the same package it imports}; ``from . import x`` counts
    as importing ``pkg.x`` when that is a module, else ``pkg``."""
    modules = {module_name(p, root): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typing_only = {id(n) for block in ast.walk(tree) if _is_type_checking(block)
                       for n in ast.walk(block)}
        for node in ast.walk(tree):
            if id(node) in typing_only:  # `if TYPE_CHECKING:` imports never run
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - node.level + 1]
                    prefix = ".".join(base + ([node.module] if node.module else []))
                else:
                    prefix = node.module or ""
                targets = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in modules else prefix
                           for a in node.names]
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                # A package's __init__ importing its own children is not a cycle edge
                # worth reporting (Python imports the package first by construction).
                if t and t != name and not t.startswith(name + "."):
                    graph[name].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles_in_tetherjax():
    # The top-level package re-exports everything, so edges *into* tetherjax/__init__
    # (`from .. import __version__`) are ignored: they read a name set before the
    # subpackages are imported.
    graph = import_graph(ROOT)
    graph = {m: {t for t in ts if t != "tetherjax"} for m, ts in graph.items()}
    assert cycles(graph) == []


def test_the_walker_finds_a_real_cycle(tmp_path):
    pkg = tmp_path / "cyc"
    (pkg / "_sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "_sub" / "__init__.py").write_text("")
    (pkg / "_sub" / "a.py").write_text("from .b import thing\n")
    (pkg / "_sub" / "b.py").write_text("def thing():\n    from . import a  # lazy, still a cycle\n")
    (pkg / "c.py").write_text("from ._sub.a import thing\n")
    found = cycles(import_graph(pkg))
    assert found == [["cyc._sub.a", "cyc._sub.b"]]


KERNELS = ("_model", "_equilibrium", "_linearisation", "_spectrum", "_stability", "_boundary")
SHELL = ("tomllib", "xarray", "matplotlib", "tetherjax._cli", "argparse")


@pytest.mark.parametrize("stage", KERNELS)
def test_kernels_do_not_import_the_shell(stage):
    for path in (ROOT / stage).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] if not node.level else ["tetherjax." + node.module]
            for n in names:
                assert not n.startswith(SHELL), f"{path.name} imports {n}"
