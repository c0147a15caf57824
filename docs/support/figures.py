"""The site's figures, made while the site is built.

Every figure on the site is the output of a command that a reader can run as printed:
the command line (``tetherjax sweep``, ``tetherjax risk``, ``tetherjax criticality``)
or a script under ``docs/``. No figure is committed (the README's landing image is
the one exception; ``tests/test_landing_image.py`` regenerates it and compares).

:func:`start` (the hooks' ``on_pre_build``) launches the jobs in the background, one
after another, so that they run while the pages' own code executes. :func:`figure`
and :func:`output`, called from a page's executed block, return placeholders;
:func:`fill` (the hooks' ``on_post_page``, which mkdocs calls only once every page's
code has run) waits for each job a page names and puts in its PNG, with the command
that made it and how long that took, or what it printed.

Cache by input hash: a job's outputs are kept in
``.docs-cache/figures/NAME-KEY/`` (beside ``mkdocs.yml``) where KEY is the SHA-256 of
the job's command, the bytes of its input files and of every file of the tetherjax
package that the build imports, and the versions of the libraries that compute and
draw it. A rebuild with nothing changed reuses the outputs; any change to the code,
the inputs or the libraries makes them again. ``TETHERJAX_DOCS_CACHE=off`` makes every
figure afresh. A cache folder appears at its final name only once complete (written
under a temporary name, then renamed).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import html
import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

OUT = "{out}"  # replaced by the job's output folder in its command


@dataclasses.dataclass(frozen=True)
class Job:
    """One command that writes figures into a folder.

    Attributes:
        name: the job's name (a cache folder's prefix).
        argv: the command as a reader runs it from the repository's root, with
            ``{out}`` where the output folder goes.
        inputs: files (relative to the repository's root) whose bytes the figures
            depend on, beside the package and the command.
    """

    name: str
    argv: tuple[str, ...]
    inputs: tuple[str, ...] = ()

    def shown(self) -> str:
        """The command as printed on the page (the output folder as ``results``)."""
        return " ".join("results" if a == OUT else a for a in self.argv)


# The longest first: the pages wait for all of them only at the end of the build.
JOBS = {
    job.name: job
    for job in (
        Job(
            "criticality-nonlinear",
            ("python", "docs/criticality_nonlinear.py", "--docs", "-o", OUT),
            ("docs/criticality_nonlinear.py",),
        ),
        Job("criticality-map", ("tetherjax", "criticality", "-o", OUT)),
        Job(
            "continue-note",
            ("tetherjax", "continue", "--model", "tetherjax.models:note", "--parameter", "ea_m",
             "--lo", "1", "--hi", "100", "--set", "lam=1e-5", "-o", OUT),
        ),
        Job(
            "flexible-tether",
            ("python", "docs/flexible_tether.py", "--docs", "-o", OUT),
            ("docs/flexible_tether.py",),
        ),
        Job(
            "altitude-solar-cycle",
            ("tetherjax", "sweep", "sweeps/altitude-solar-cycle.toml", "-o", OUT),
            ("sweeps/altitude-solar-cycle.toml",),
        ),
        Job(
            "risk-solar-220km",
            ("tetherjax", "risk", "risks/solar-220km.toml", "-o", OUT),
            ("risks/solar-220km.toml",),
        ),
        Job(
            "reel-gains",
            ("tetherjax", "sweep", "sweeps/reel-gains.toml", "-o", OUT),
            ("sweeps/reel-gains.toml",),
        ),
    )
}

_LIBRARIES = ("jax", "jaxlib", "numpy", "matplotlib", "diffrax", "optimistix", "pymsis", "xarray")


@dataclasses.dataclass
class _Run:
    job: Job
    folder: Path
    reused: bool = False
    seconds: float | None = None
    error: str | None = None
    done: threading.Event = dataclasses.field(default_factory=threading.Event)


_RUNS: dict[str, _Run] = {}
_WORKER: threading.Thread | None = None


def _package() -> Path:
    spec = importlib.util.find_spec("tetherjax")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("the docs build needs tetherjax installed (pip install '.[docs]')")
    return Path(next(iter(spec.submodule_search_locations)))


@functools.cache
def _code_digest() -> bytes:
    """SHA-256 of every file of the installed package and of the libraries' versions:
    what every job's figures depend on beside its own command and inputs."""
    h = hashlib.sha256()
    pkg = _package()
    for f in sorted(p for p in pkg.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        h.update(str(f.relative_to(pkg)).encode() + b"\0" + f.read_bytes())
    for lib in _LIBRARIES:
        try:
            h.update(f"{lib}=={importlib.metadata.version(lib)}".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{lib} absent".encode())
    return h.digest()


def _key(job: Job, root: Path) -> str:
    h = hashlib.sha256(_code_digest())
    h.update(json.dumps(job.argv).encode())
    for name in job.inputs:
        h.update(name.encode() + b"\0" + (root / name).read_bytes())
    return h.hexdigest()[:20]


def _cache_root(root: Path) -> Path:
    return root / ".docs-cache" / "figures"


def _command(job: Job, out: Path) -> list[str]:
    argv = [str(out) if a == OUT else a for a in job.argv]
    if argv[0] == "python":
        argv[0] = sys.executable
    elif argv[0] == "tetherjax":
        argv[:1] = [sys.executable, "-m", "tetherjax"]
    return argv


def _make(run: _Run, root: Path) -> None:
    final = run.folder
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        (tmp / "out").mkdir()
        started = time.perf_counter()
        proc = subprocess.run(
            _command(run.job, tmp / "out"),
            cwd=root,
            capture_output=True,
            text=True,
            env={**os.environ, "MPLBACKEND": "Agg"},
        )
        seconds = time.perf_counter() - started
        if proc.returncode != 0:
            tail = (proc.stdout + proc.stderr)[-3000:]
            raise RuntimeError(f"`{run.job.shown()}` exited {proc.returncode}:\n{tail}")
        (tmp / "out" / "job.json").write_text(
            json.dumps({"command": run.job.shown(), "seconds": seconds, "stdout": proc.stdout[-20000:]})
        )
        os.replace(tmp / "out", final)  # complete, then at its final name
        run.seconds = seconds
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _work(root: Path) -> None:
    for run in _RUNS.values():
        try:
            if not run.reused:
                _make(run, root)
        except Exception as exc:  # reported on the page that shows the figure
            run.error = str(exc)
        finally:
            run.done.set()


def start(root: str | os.PathLike) -> None:
    """Start making every job's figures in the background (reusing cached ones)."""
    global _WORKER
    if _WORKER is not None:
        return
    root = Path(root).resolve()
    cache = _cache_root(root)
    cache.mkdir(parents=True, exist_ok=True)
    for stale in cache.glob(".*"):  # the temporary folder of a build that was killed
        shutil.rmtree(stale, ignore_errors=True)
    fresh = os.environ.get("TETHERJAX_DOCS_CACHE", "").lower() in ("off", "0", "no")
    for job in JOBS.values():
        folder = cache / f"{job.name}-{_key(job, root)}"
        run = _Run(job, folder)
        if folder.is_dir() and not fresh:
            meta = json.loads((folder / "job.json").read_text())
            run.reused, run.seconds = True, meta["seconds"]
        elif folder.is_dir():
            shutil.rmtree(folder)
        _RUNS[job.name] = run
    _WORKER = threading.Thread(target=_work, args=(root,), daemon=True, name="docs-figures")
    _WORKER.start()


def _check_name(name: str) -> None:
    if name not in JOBS:
        raise KeyError(f"no figure job {name!r}; the jobs are {sorted(JOBS)}")


def _finished(name: str) -> _Run:
    _check_name(name)
    if _WORKER is None:  # a page executed outside the hooks (a test, a reader)
        start(Path(__file__).resolve().parents[2])
    run = _RUNS[name]
    run.done.wait()
    if run.error:
        raise RuntimeError(run.error)
    return run


_MARK = re.compile(r"@@tetherjax-(figure|output):([\w-]+)(?::([\w.-]+):([^:@]*):([\w%.]*))?@@")


def output(name: str) -> str:
    """A placeholder for what the job's command printed (its last 20,000 characters).

    Print it from a block with ``result="text"``; :func:`fill` puts the text in once the
    job is done, so that a page never waits for a job while later pages could render.
    """
    _check_name(name)
    return f"@@tetherjax-output:{name}@@"


def figure(name: str, png: str, *, alt: str | None = None, width: str = "100%") -> str:
    """A placeholder for the job's PNG ``png``, filled by :func:`fill`.

    Print it from a block with ``html="1"``.
    """
    _check_name(name)
    return f"<div>@@tetherjax-figure:{name}:{png}:{alt or png}:{width}@@</div>"


def _figure_html(run: _Run, png: str, alt: str, width: str) -> str:
    import base64

    path = run.folder / png
    if not path.is_file():
        made = sorted(p.name for p in run.folder.iterdir())
        raise FileNotFoundError(f"`{run.job.shown()}` wrote no {png} (it wrote {made})")
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    when = "reused from the build cache; it took" if run.reused else "made while this site was built, in"
    return (
        f'<figure><img alt="{html.escape(alt)}" style="width:{width}" src="data:image/png;base64,{data}">'
        f"<figcaption><code>{html.escape(run.job.shown())}</code> wrote <code>{png}</code> "
        f"({when} {run.seconds:.0f} s on the build machine, beside the pages' own code)"
        f"</figcaption></figure>"
    )


def fill(page_html: str) -> str:
    """``page_html`` with every placeholder replaced, waiting for the jobs it names."""

    def one(m: re.Match) -> str:
        run = _finished(m.group(2))
        if m.group(1) == "output":
            text = json.loads((run.folder / "job.json").read_text())["stdout"].strip()
            return html.escape(text, quote=False)
        return _figure_html(run, m.group(3), m.group(4), m.group(5))

    return _MARK.sub(one, page_html)
