"""A Griffe extension for the API reference: docstrings are written for readers of
the source (reST roles such as ``:func:`~tetherjax.find_boundary``` and the private
modules where the code lives); on the site they read as Markdown with links.

* a role whose target is a public name of ``tetherjax`` becomes a link to its entry
  (``[`find_boundary`][tetherjax.find_boundary]``);
* any other role becomes inline code of its last component (``hopf_coefficients``,
  ``xarray.Dataset`` keeps its package);
* a dotted private path ``tetherjax._x.y.z`` becomes the public name of ``z`` where it
  has one, else ``z`` alone — no private name reaches a page.

:func:`rewrite` is the pure text transformation (tested in tests/test_docs_api.py)."""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|data|mod|meth|attr|exc|obj|const):`([^`]+)`")
_PRIVATE = re.compile(r"\btetherjax(?:\.[A-Za-z_][A-Za-z0-9_]*)*\._[A-Za-z0-9_]+(?:\.[A-Za-z_][A-Za-z0-9_]*)*")


def public_names() -> set[str]:
    import tetherjax

    return {n for n in dir(tetherjax) if not n.startswith("_")} | {"models"}


def _target(text: str) -> str:
    # `Title <target>` form, then the "~" (short display) and "." (relative) prefixes
    m = re.fullmatch(r"[^<]*<([^>]+)>", text)
    return (m.group(1) if m else text).strip().lstrip("~").lstrip(".")


def _code_for(path: str, public: set[str]) -> str:
    parts = path.split(".")
    if parts[0] == "tetherjax":
        parts = parts[1:]
        last = parts[-1] if parts else "tetherjax"
        # tetherjax.Model.find_boundary -> link the method's class page entry
        if parts and parts[0] in public and not parts[0].startswith("_"):
            shown = ".".join(parts)
            return f"[`{shown}`][tetherjax.{shown}]"
        if last in public:
            return f"[`{last}`][tetherjax.{last}]"
        return f"`{last}`"
    if parts[0] in public:  # a bare public name, e.g. :func:`find_boundary`
        shown = ".".join(parts)
        return f"[`{shown}`][tetherjax.{shown}]"
    if len(parts) > 1 and parts[0] in ("xarray", "jax", "numpy", "np", "jnp", "os", "diffrax",
                                          "optimistix", "zarr", "matplotlib", "pymsis"):
        return f"`{path}`"
    if parts[-1] in public:  # a relative path to a public object, e.g. .lyapunov.hopf_coefficients
        return f"[`{parts[-1]}`][tetherjax.{parts[-1]}]"
    return f"`{parts[-1]}`"


def rewrite(text: str, public: set[str] | None = None) -> str:
    """The docstring ``text`` with roles and private paths made readable (above)."""
    public = public_names() if public is None else public
    text = _ROLE.sub(lambda m: _code_for(_target(m.group(1)), public), text)

    def private(m: re.Match) -> str:
        parts = m.group(0).split(".")
        last = parts[-1]
        return f"tetherjax.{last}" if last in public else last

    # ``tetherjax._x.y`` (a reST literal) first, so the backticks are not doubled
    text = re.sub(r"``(" + _PRIVATE.pattern + r")``", lambda m: "`" + private(_PRIVATE.match(m.group(1))) + "`", text)
    return _PRIVATE.sub(private, text)


class PublicNames(griffe.Extension):
    """Rewrite every docstring of the ``tetherjax`` package once it is loaded."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        if pkg.name != "tetherjax":
            return
        public = public_names()
        seen: set[int] = set()

        def visit(obj) -> None:
            if id(obj) in seen or obj.is_alias:
                return
            seen.add(id(obj))
            if obj.docstring is not None:
                obj.docstring.value = rewrite(obj.docstring.value, public)
            for member in obj.members.values():
                if not member.is_alias:
                    visit(member)

        visit(pkg)
