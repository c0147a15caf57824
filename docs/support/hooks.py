"""MkDocs hooks for the tetherjax site.

* Puts ``docs/support`` on ``sys.path`` so that the pages' executed code blocks can
  ``import docs_support`` (figures as inline PNGs, tables from data).
* Expands ``<!-- api-reference: TOPIC -->`` on the pages of ``docs/reference/api/``
  into one mkdocstrings directive per public name of ``tetherjax`` on that topic
  (``api_topics.py``); a public name that no topic claims stops the build, so the API
  reference can never miss a name.
* Starts making the site's figures in the background before the first page renders
  (``figures.py``: each figure is a command's output, cached by input hash); the
  pages' ``figures.figure(...)`` blocks leave placeholders that ``on_post_page`` fills.
* Logs how long each page took to render (its executed code included), so that a slow
  build names its slow pages (``mkdocs build`` prints them at INFO level).
"""

from __future__ import annotations

import logging
import os
import sys
import time

_LOG = logging.getLogger("mkdocs.hooks.tetherjax")
_STARTED: dict[str, float] = {}

_HERE = os.path.dirname(os.path.abspath(__file__))


def on_config(config, **kwargs):
    if _HERE not in sys.path:
        sys.path.insert(0, _HERE)
    os.environ.setdefault("MPLBACKEND", "Agg")
    os.environ.setdefault("TETHERJAX_DOCS_BUILD", "1")
    return config


def on_pre_build(config, **kwargs):
    import figures

    figures.start(os.path.dirname(os.path.abspath(config.config_file_path)))


def on_post_page(output, page, config, **kwargs):
    import figures

    return figures.fill(output)


def on_page_markdown(markdown, page, config, files, **kwargs):
    import re

    _STARTED[page.file.src_uri] = time.perf_counter()
    if "<!-- api-reference" not in markdown:
        return markdown
    import api_topics

    return re.sub(r"<!-- api-reference: (\w+) -->", lambda m: api_topics.page_markdown(m.group(1)), markdown)


def on_page_content(html, page, config, files, **kwargs):
    started = _STARTED.pop(page.file.src_uri, None)
    if started is not None:
        _LOG.info("page %s rendered in %.1f s", page.file.src_uri, time.perf_counter() - started)
    return html
