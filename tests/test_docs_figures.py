"""Every figure on the documentation site is made while the site is built
(``docs/support/figures.py``): no page shows a committed image, every figure job is
shown on a page, the build cache's key changes with what the figures depend on, and
the one committed image, the README's landing figure, is what the Quick-start sweep
draws today."""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = sorted((ROOT / "docs").rglob("*.md"))
IMAGE_LINK = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)|<img[^>]+src=\"(?!data:)([^\"]+)\"")


@pytest.fixture()
def figures(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "docs" / "support"))
    sys.modules.pop("figures", None)
    return importlib.import_module("figures")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_shows_a_committed_image(page):
    links = [a or b for a, b in IMAGE_LINK.findall(page.read_text(encoding="utf-8"))]
    assert not links, f"{page.relative_to(ROOT)} links image files {links}: make them in figures.py"


def test_the_docs_folder_holds_no_image_but_the_landing_figure():
    images = sorted(str(p.relative_to(ROOT)) for ext in ("png", "svg", "jpg", "gif")
                    for p in (ROOT / "docs").rglob(f"*.{ext}"))
    assert images == ["docs/paper-lambda-ea.png"]


def test_every_figure_job_is_shown_on_a_page(figures):
    text = "\n".join(p.read_text(encoding="utf-8") for p in PAGES)
    shown = set(re.findall(r'figure\("([\w-]+)"', text))
    assert shown == set(figures.JOBS), (shown, set(figures.JOBS))
    for job in figures.JOBS.values():
        for name in job.inputs:
            assert (ROOT / name).is_file(), name


def test_the_cache_key_follows_the_command_and_the_inputs(figures, tmp_path):
    (tmp_path / "in.toml").write_text("a = 1\n")
    job = figures.Job("j", ("tetherjax", "sweep", "in.toml", "-o", figures.OUT), ("in.toml",))
    key = figures._key(job, tmp_path)
    assert figures._key(job, tmp_path) == key
    (tmp_path / "in.toml").write_text("a = 2\n")
    assert figures._key(job, tmp_path) != key
    other = figures.Job("j", ("tetherjax", "sweep", "in.toml", "--dry-run", "-o", figures.OUT), ("in.toml",))
    assert figures._key(other, tmp_path) != figures._key(job, tmp_path)


def test_placeholders_are_filled_with_the_jobs_figure_and_output(figures, tmp_path, monkeypatch):
    script = tmp_path / "draw.py"
    script.write_text("import sys, pathlib\nout = pathlib.Path(sys.argv[1])\n"
                      "(out / 'a.png').write_bytes(b'PNG')\nprint('made <a> & more')\n")
    job = figures.Job("ok", ("python", "draw.py", figures.OUT), ("draw.py",))
    monkeypatch.setattr(figures, "JOBS", {"ok": job})
    figures.start(tmp_path)
    page = f"<p>{figures.output('ok')}</p>{figures.figure('ok', 'a.png', alt='A')}"
    html = figures.fill(page)
    assert "made &lt;a&gt; &amp; more" in html and "@@" not in html
    assert 'alt="A"' in html and "data:image/png;base64,UE5H" in html and "<code>python draw.py results</code>" in html
    (folder,) = (tmp_path / ".docs-cache" / "figures").iterdir()
    assert folder.name.startswith("ok-") and (folder / "a.png").read_bytes() == b"PNG"
    # A second build finds it in the cache: same folder, nothing run again.
    sys.modules.pop("figures")
    again = importlib.import_module("figures")
    monkeypatch.setattr(again, "JOBS", {"ok": job})
    (folder / "a.png").write_bytes(b"OLD")   # not remade: the key did not change
    again.start(tmp_path)
    assert "reused from the build cache" in again.fill(again.figure("ok", "a.png"))
    assert (folder / "a.png").read_bytes() == b"OLD"


def test_a_failing_job_is_reported_and_leaves_no_cache_folder(figures, tmp_path, monkeypatch):
    job = figures.Job("broken", ("tetherjax", "sweep", "missing.toml", "-o", figures.OUT))
    monkeypatch.setattr(figures, "JOBS", {"broken": job})
    figures.start(tmp_path)
    with pytest.raises(RuntimeError, match=r"tetherjax sweep missing.toml -o results` exited"):
        figures.fill(figures.figure("broken", "broken.png"))
    assert list((tmp_path / ".docs-cache" / "figures").iterdir()) == []


def test_the_readme_landing_figure_is_what_the_quick_start_sweep_draws(tmp_path, monkeypatch):
    import matplotlib.image as mpimg

    from tetherjax._cli.main import main

    monkeypatch.chdir(ROOT)
    assert main(["sweep", "sweeps/paper-lambda-ea.toml", "-o", str(tmp_path)]) == 0
    new = mpimg.imread(tmp_path / "paper-lambda-ea.png")
    old = mpimg.imread(ROOT / "docs" / "paper-lambda-ea.png")
    assert new.shape == old.shape, "regenerate it: tetherjax sweep sweeps/paper-lambda-ea.toml && cp results/paper-lambda-ea.png docs/"
    # Equal but for anti-aliasing: matplotlib's text and line rasterisation may move
    # single edge pixels between its versions; a changed map moves thousands.
    differs = np.abs(new - old).max(axis=-1) > 2 / 255
    assert differs.mean() < 2e-3, (
        f"{differs.sum()} pixels differ: regenerate it with "
        "`tetherjax sweep sweeps/paper-lambda-ea.toml && cp results/paper-lambda-ea.png docs/`")
