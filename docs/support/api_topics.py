"""The Python API reference, by topic: which page each public name of ``tetherjax``
is documented on, and the Markdown that expands a page's marker.

A name goes to the first topic whose module prefix matches the module that defines
it (constants are placed by name).  :func:`topic_of` raises for a public name that no
topic claims, so the reference cannot silently miss one."""

from __future__ import annotations

TOPICS: dict[str, tuple[str, tuple[str, ...]]] = {
    # page slug: (title, module prefixes, most specific first across pages)
    "models": ("Your own model", (
        "tetherjax._model.model", "tetherjax._model.parameters", "tetherjax._equilibrium.newton",
        "tetherjax._boundary.model_search", "tetherjax._criticality.generic", "tetherjax._continuation")),
    "kernels": ("The Note's kernels", (
        "tetherjax._model", "tetherjax._equilibrium", "tetherjax._linearisation",
        "tetherjax._spectrum", "tetherjax._stability", "tetherjax._numerics")),
    "boundaries": ("Boundaries and gradients", ("tetherjax._boundary",)),
    "criticality": ("Criticality of the onset", ("tetherjax._criticality",)),
    "sweeps": ("Sweeps, stores and maps", ("tetherjax._sweep", "tetherjax._output")),
    "simulation": ("Nonlinear simulation", ("tetherjax._simulate",)),
    "physics": ("Physical inputs and atmospheres", ("tetherjax._physics",)),
    "risk": ("Risk under uncertainty", ("tetherjax._risk",)),
}

CONSTANTS = {"FIELDS": "kernels", "UNITS": "kernels", "MAX_TETHER_TO_RADIUS": "kernels",
             "SOLAR_ACTIVITY": "physics"}


def defining_module(name: str) -> str:
    import tetherjax

    obj = getattr(tetherjax, name)
    module = getattr(obj, "__module__", None)
    return module if isinstance(module, str) else ""


def topic_of(name: str) -> str:
    if name in CONSTANTS:
        return CONSTANTS[name]
    module = defining_module(name)
    for slug, (_, prefixes) in TOPICS.items():
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return slug
    raise LookupError(f"tetherjax.{name} (defined in {module or '?'}) is on no API page: "
                      "add its module to docs/support/api_topics.py")


def names_by_topic() -> dict[str, list[str]]:
    from docs_support import public_names

    out: dict[str, list[str]] = {slug: [] for slug in TOPICS}
    for name in public_names():
        out[topic_of(name)].append(name)
    return out


def page_markdown(slug: str) -> str:
    """One mkdocstrings directive per public name of the topic, in the order
    ``tetherjax/__init__.py`` lists them."""
    return "\n".join(f"::: tetherjax.{name}\n" for name in names_by_topic()[slug])
