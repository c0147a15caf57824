"""Helpers for the code that the documentation pages execute at build time."""

from __future__ import annotations

import base64
import inspect
import io


def show(fig, *, width: str = "100%", alt: str = "figure") -> str:
    """A matplotlib figure as an inline PNG ``<img>`` (print it in a block with ``html="1"``)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="{alt}" style="width:{width}" src="data:image/png;base64,{data}">'


def show_png(path, *, width: str = "100%", alt: str = "figure") -> str:
    """A PNG file written by tetherjax as an inline ``<img>`` (print it, ``html="1"``)."""
    with open(path, "rb") as f:
        data = base64.b64encode(f.read()).decode("ascii")
    return f'<img alt="{alt}" style="width:{width}" src="data:image/png;base64,{data}">'


def table(header, rows) -> str:
    """A Markdown table (print it in the page's block)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def public_names() -> list[str]:
    """The names ``tetherjax/__init__.py`` re-exports, in the order it lists them."""
    import tetherjax

    source = inspect.getsource(tetherjax)
    names = []
    for line in source.splitlines():
        line = line.strip()
        if line.startswith("from .") and " import " in line and " as " in line:
            name = line.split(" as ")[-1].split("#")[0].strip()
            if not name.startswith("_") and name not in names:
                names.append(name)
    return names
