"""Adversarial reliability campaign for store sweeps and outputs (issue 11).

Not a test (it takes minutes): a script that attacks `tetherjax sweep --store` the
way a cluster, a user or a full disk would, and counts how often the store ends
byte-identical to the store of one uninterrupted run.

    python benchmarks/reliability.py [--kills 12] [--terms 6] [--writers 4] [--damage 12]
                                     [--metadata 51] [--only metadata,...]

Trials:
  kill     SIGKILL at a random moment (possibly several times), then resume
  term     SIGTERM at a random moment: exit status 143, one line, then resume
  writers  2 or 3 processes start the same new store at once
  damage   a finished store with chunks deleted / overwritten / truncated, markers
           edited / unparseable / stray: `tetherjax verify` must flag it, resume
           must repair it
  metadata a finished store with one coordinate chunk or metadata document changed
           (issue 27): a flipped byte in a coordinate chunk, an array's dtype, shape,
           chunks, fill value, order, compressor or filters, an attribute that changes
           decoded values (scale_factor, add_offset, _FillValue, missing_value, units,
           calendar) in .zattrs and .zmetadata or in .zmetadata only, reversed
           dimension names, a deleted metadata document: `tetherjax verify` must name
           it (exit 1), a resumed sweep must refuse it in one line (exit 2) and leave
           it byte for byte as it was
  disk     a real 1-MiB tmpfs (needs root; skipped otherwise): NetCDF output and a
           store that do not fit; one line + exit 2, nothing at the final name; the
           store resumes to identical once the disk is grown
  files    hostile sweep and risk files (nested, endless, huge grids, unplottable
           axes, modules that run code): exit 2, one line, nothing written
           (`--only files` runs these alone, in a few minutes)
  outputs  (issue 27; --outputs N trials each) lock-link: a symlink (to a file, a
           folder, nowhere), folder, FIFO or hard link at STORE.lock; lock-spelling:
           a second writer through a symlink to the store; output-links: links at
           NAME.nc, NAME.png and the old temporary names; full-disk: the disk fills
           after a random number of blocks (fault injection), then resume;
           full-tmpfs: a real tmpfs of random size (root only); long-name: sweep and
           store names around NAME_MAX; signal-write: SIGINT/SIGTERM during the
           NetCDF write.  Each must be a clear refusal (exit status, one line) or a
           correct run, with every file outside the output untouched.
  extremes (issue 27.4) 3 x 200,000 points over the whole valid domain of the Note's
           groups: the risk verdict equals is_stable sample by sample, λ* is finite
           wherever it exists, nothing finite where there is no steady state
  hangs    the programs of issue 27.15 that deadlocked in jaxlib's batched LAPACK
           (a 1000 x 100 criticality map, a 1e6-point reel is_stable, a 1e3-point reel
           boundary search), each in a fresh process under a 600 s watchdog
           ("identical" counts the runs that ended)
  peers    two --distributed processes on 127.0.0.1, one SIGKILLed at a random
           moment: the other ends with one line (exit 1), both resume the store to
           complete; and a rank started alone times out with one line
  cluster  (issue 24; --cluster N trials) a `--scheduler` store sweep on a Dask
           LocalCluster of 2 worker processes, with a worker (restarted by its
           nanny) or the client process SIGKILLed at a random moment; after a killed
           client the same command again.  The run must end with exit 0, the store
           byte-identical to the one-process store and `tetherjax verify` passing
Every comparison is of every file of the store, byte for byte (the lock file is
never left behind either).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TOML = """name = "campaign"
quantities = ["stable", "lambda_crit", "X", "strain"]
[axes.ea_m]
start = 0.3
stop = 200.0
num = 13
spacing = "log"
[axes.lam]
start = 1e-7
stop = 1e-3
num = 280
spacing = "log"
[axes.rho_cds_m]
start = 1e-11
stop = 2e-8
num = 6
spacing = "log"
"""
CHUNK = "300"
CODE = (
    "import sys, tetherjax._sweep.engine as m; m.TILE_POINTS = 64 * 64; m.MAX_LAM_TILE = 64\n"
    "from tetherjax._cli.main import main; sys.exit(main())\n"
)


def files(store: Path) -> dict[str, bytes]:
    return {str(p.relative_to(store)): p.read_bytes() for p in sorted(store.rglob("*")) if p.is_file()}


class Campaign:
    def __init__(self, work: Path, seed: int) -> None:
        self.work = work
        self.rng = random.Random(seed)
        self.toml = work / "campaign.toml"
        self.toml.write_text(TOML)
        self.env = dict(os.environ, JAX_PLATFORMS="cpu", TETHERJAX_CACHE_DIR=str(work / "cache"))
        self.results: dict[str, list[bool]] = {}
        self.notes: list[str] = []
        self.n = 0
        self.early_terms = 0
        self.counts: dict[str, list[int]] = {}  # kind: [tried, detected, refused]

    def start(self, store: Path, out: Path | None = None, quiet=True) -> subprocess.Popen:
        args = [sys.executable, "-c", CODE, "sweep", str(self.toml), "--store", str(store),
                "--chunk-size", CHUNK, "-o", str(out or self.work / "out")]
        if quiet:
            args.append("--quiet")
        return subprocess.Popen(args, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def run(self, store: Path) -> subprocess.CompletedProcess:
        p = self.start(store)
        out, err = p.communicate(timeout=600)
        return subprocess.CompletedProcess(p.args, p.returncode, out, err)

    def fresh(self, name: str) -> Path:
        self.n += 1
        return self.work / f"{name}-{self.n}.zarr"

    def record(self, kind: str, ok: bool, note: str = "", word: str = "identical") -> None:
        self.results.setdefault(kind, []).append(ok)
        if not ok:
            self.notes.append(f"{kind}: {note}")
        print(f"  {kind:8s} trial {len(self.results[kind]):3d}: {word if ok else 'FAILED ' + note}",
              flush=True)

    def identical(self, store: Path) -> bool:
        lock = store.with_name(store.name + ".lock")
        return files(store) == self.reference and not lock.exists()

    def reference_run(self) -> None:
        store = self.work / "reference.zarr"
        start = time.monotonic()
        r = self.run(store)
        assert r.returncode == 0, r.stderr
        self.full_s = time.monotonic() - start
        self.reference = files(store)
        print(f"reference: {len(self.reference)} files, an uninterrupted run takes {self.full_s:.1f} s")

    # ----------------------------------------------------------------- trials

    def kill(self, sig: int, kind: str) -> None:
        store = self.fresh(kind)
        kills = self.rng.randint(1, 3) if sig == signal.SIGKILL else 1
        attempts = 0
        while kills > 0 and attempts < 6:
            attempts += 1
            p = self.start(store)
            time.sleep(self.rng.uniform(0.5, self.full_s))
            p.send_signal(sig)
            _, err = p.communicate(timeout=120)
            if sig == signal.SIGTERM and p.returncode == -signal.SIGTERM and not store.exists():
                # Before the CLI's main() runs (Python importing JAX, about a second)
                # SIGTERM has its default effect: no message, and nothing was written.
                self.early_terms += 1
                continue
            kills -= 1
            if sig == signal.SIGTERM and p.returncode not in (0, 143):
                return self.record(kind, False, f"exit status {p.returncode}: {err[-300:]}")
            if sig == signal.SIGTERM and p.returncode == 143:
                lines = [x for x in err.splitlines() if x.strip()]
                if len(lines) != 1 or "terminated" not in lines[0] or "Task was destroyed" in err:
                    return self.record(kind, False, f"stderr not one line: {err[-300:]!r}")
        r = self.run(store)
        if r.returncode != 0:
            return self.record(kind, False, f"resume failed: {r.stderr[-300:]}")
        self.record(kind, self.identical(store), "store differs from the reference")

    def writers(self) -> None:
        store = self.fresh("writers")
        procs = [self.start(store) for _ in range(self.rng.choice((2, 3)))]
        codes = [p.communicate(timeout=600) and p.returncode for p in procs]
        if any(codes):
            return self.record("writers", False, f"exit statuses {codes}")
        self.record("writers", self.identical(store), "store differs from the reference")

    def damage(self) -> None:
        store = self.fresh("damage")
        shutil.copytree(self.work / "reference.zarr", store)
        chunks = [p for p in store.rglob("*") if p.is_file() and "/." not in str(p.relative_to(store))
                  and not p.name.startswith(".") and p.parent.name != "done"]
        chunks = [p for p in chunks if p.parent.name not in ("ea_m", "lam", "rho_cds_m")]
        markers = sorted((store / ".tetherjax" / "done").iterdir())
        how = self.rng.choice(["delete chunk", "garbage chunk", "truncate chunk", "edit marker",
                               "unparseable marker", "stray marker", "delete marker"])
        victim = self.rng.choice(markers if "marker" in how else chunks)
        if how == "delete chunk" or how == "delete marker":
            victim.unlink()
        elif how == "garbage chunk":
            victim.write_bytes(os.urandom(max(victim.stat().st_size, 1)))
        elif how == "truncate chunk":
            victim.write_bytes(victim.read_bytes()[: self.rng.randint(0, victim.stat().st_size - 1)])
        elif how == "edit marker":
            victim.write_text(victim.read_text().replace('"valid": ', '"valid": 1', 1))
        elif how == "unparseable marker":
            victim.write_text("{garbage")
        elif how == "stray marker":
            (victim.parent / "999").write_text("{}")
        check = subprocess.run([sys.executable, "-m", "tetherjax", "verify", str(store)], env=self.env,
                               capture_output=True, text=True)
        flagged = check.returncode == 1 if how not in ("stray marker", "delete marker") else (
            check.returncode == 0 and ("ignored" in check.stdout or "not computed yet" in check.stdout))
        r = self.run(store)
        if how == "stray marker":
            (store / ".tetherjax" / "done" / "999").unlink()  # ignored, reported; not ours to delete
        same = r.returncode == 0 and self.identical(store)
        self.record("damage", flagged and same, f"{how} on {victim.name}: verify {check.returncode}, "
                    f"resume {r.returncode}, identical {same}")

    DECODING = {"scale_factor": 2.0, "add_offset": 1.0, "_FillValue": 0.0, "missing_value": 0.0,
                "units": "furlong", "calendar": "noleap"}

    def _mutate(self, key: str, value):
        """Another value for the .zarray property ``key`` (one a reader would act on)."""
        if key == "dtype":
            return value.replace("<", ">") if "<" in value else "|u1"
        if key in ("shape", "chunks"):
            return [value[0] + 1, *value[1:]]
        if key == "fill_value":
            return {"NaN": 0.0, None: 0, False: True}.get(value, None)
        if key == "order":
            return "F"
        if key == "compressor":
            return None if value else {"id": "zlib", "level": 1}
        return [{"id": "delta", "dtype": "<f8"}]  # filters

    def metadata(self) -> None:
        store = self.fresh("metadata")
        shutil.copytree(self.work / "reference.zarr", store)
        meta = json.loads((store / ".zmetadata").read_text())
        arrays = sorted(k.split("/")[0] for k in meta["metadata"] if k.endswith("/.zarray"))
        name = self.rng.choice(arrays)
        how = self.rng.choice(["flip coordinate byte", "change property", "add decoding attribute",
                               "in .zmetadata only", "delete document", "reverse dimensions"])
        if how == "reverse dimensions":
            name = self.rng.choice([a for a in arrays if len(meta["metadata"][f"{a}/.zattrs"]
                                                                ["_ARRAY_DIMENSIONS"]) > 1])

        def change(key: str, edit, file_too: bool = True) -> None:
            edit(meta["metadata"][key])
            (store / ".zmetadata").write_text(json.dumps(meta))
            if file_too:
                doc = json.loads((store / key).read_text())
                edit(doc)
                (store / key).write_text(json.dumps(doc))

        if how == "flip coordinate byte":
            named = f"{self.rng.choice(['ea_m', 'lam', 'rho_cds_m'])}/0"
            data = bytearray((store / named).read_bytes())
            data[self.rng.randrange(len(data))] ^= 1 << self.rng.randrange(8)
            (store / named).write_bytes(bytes(data))
        elif how == "change property":
            named = f"{name}/.zarray"
            prop = self.rng.choice(["dtype", "shape", "chunks", "fill_value", "order", "compressor", "filters"])
            change(named, lambda d: d.update({prop: self._mutate(prop, d[prop])}))
            how += f" {prop}"
        elif how in ("add decoding attribute", "in .zmetadata only"):
            named = f"{name}/.zattrs"
            attr = self.rng.choice(sorted(self.DECODING))
            change(named, lambda d: d.update({attr: self.DECODING[attr]}), how != "in .zmetadata only")
            how += f" {attr}"
        elif how == "reverse dimensions":
            named = f"{name}/.zattrs"
            change(named, lambda d: d.update(_ARRAY_DIMENSIONS=d["_ARRAY_DIMENSIONS"][::-1]))
        else:
            named = self.rng.choice([".zmetadata", ".zattrs", ".zgroup", f"{name}/.zarray", f"{name}/.zattrs"])
            (store / named).unlink()
        before = files(store)
        check = subprocess.run([sys.executable, "-m", "tetherjax", "verify", str(store)], env=self.env,
                               capture_output=True, text=True)
        detected = check.returncode == 1 and named in check.stdout
        r = self.run(store)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        refused = (r.returncode == 2 and len(lines) == 1 and "was changed after it was made" in lines[0]
                   and files(store) == before)
        self.counts.setdefault("metadata", [0, 0, 0])
        self.counts["metadata"] = [a + b for a, b in zip(self.counts["metadata"], (1, detected, refused))]
        self.record("metadata", detected and refused, f"{how} on {named}: verify {check.returncode} "
                    f"(named: {named in check.stdout}), resume {r.returncode}: {r.stderr[-200:]!r}",
                    word=f"named and refused ({how} on {named})")

    def disk(self) -> None:
        if os.geteuid() != 0 or not shutil.which("mount"):
            self.notes.append("disk: skipped (needs root to mount a tmpfs)")
            return
        mnt = Path(tempfile.mkdtemp(prefix="tj-full-"))
        try:
            if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=32k", "tmpfs", str(mnt)]).returncode:
                self.notes.append("disk: skipped (mount failed)")
                return
            # NetCDF output that does not fit: one line, exit 2, no NAME.nc.
            p = subprocess.run([sys.executable, "-c", CODE, "sweep", str(self.toml), "-o", str(mnt),
                                "--quiet"], env=self.env, capture_output=True, text=True, timeout=600)
            lines = [x for x in p.stderr.splitlines() if x.strip()]
            ok = (p.returncode == 2 and len(lines) == 1 and "disk is full" in lines[0]
                  and not (mnt / "campaign.nc").exists() and not list(mnt.glob(".*.tmp*")))
            self.record("disk", ok, f"netcdf: exit {p.returncode}, {p.stderr[-300:]!r}")
            # A store that does not fit: stops cleanly; grown disk: resumes to identical.
            store = mnt / "s.zarr"
            subprocess.run(["mount", "-o", "remount,size=1m", str(mnt)], check=True)
            r = self.run(store)
            lines = [x for x in r.stderr.splitlines() if x.strip()]
            stopped = r.returncode == 2 and len(lines) == 1
            subprocess.run(["mount", "-o", "remount,size=64m", str(mnt)], check=True)
            r2 = self.run(store)
            self.record("disk", stopped and r2.returncode == 0 and self.identical(store),
                        f"store: first exit {r.returncode} ({r.stderr[-200:]!r}), resume {r2.returncode}")
        finally:
            subprocess.run(["umount", str(mnt)])
            mnt.rmdir()


HOSTILE_CODE = (
    "import atexit, resource, sys\n"
    "rss = sys.argv.pop(1)\n"
    "atexit.register(lambda: open(rss, 'w').write("
    "str(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)))\n"
    "from tetherjax._cli.main import main; sys.exit(main())\n"
)
RISK_BASE = '[inputs.lam]\ndistribution = "uniform"\nlow = 1e-5\nhigh = 2e-5\n'
SWEEP_BASE = 'name = "h"\nquantities = ["stable"]\n[axes.lam]\nstart = 1e-5\nstop = 1e-4\nnum = 4\n'


def hostile_files(work: Path) -> list[bool]:
    """Issue 27 items 8-10 and 14: sweep and risk files written to hurt (nested 5,000
    levels, endless, 2 MiB, not UTF-8, 10^24 points, an unplottable axis, a relative
    or an unregistered module that would run code on import, out-of-range integers).
    Each must be refused with exit status 2 and one line naming the file, no
    traceback, nothing written, no code of the file's run, and a small peak memory
    (the child's maxrss)."""
    work.mkdir(parents=True, exist_ok=True)
    (work / "evil_mod.py").write_text(
        "import pathlib\npathlib.Path(__file__).with_name('RAN').write_text('ran')\nx = 1\n")
    grid = "".join(f"[axes.{n}]\nstart = {a}\nstop = {b}\nnum = 100000000\n"
                   for n, a, b in (("lam", 1e-6, 1e-3), ("ea_m", 1.0, 100.0), ("rho_cds_m", 1e-9, 2e-9)))
    nested = "x = " + "[" * 5000 + "]" * 5000 + "\n"
    attacks: list[tuple[str, str, str | bytes]] = [
        ("sweep", "nested arrays, 5,000 levels", nested + SWEEP_BASE),
        ("risk", "nested arrays, 5,000 levels", nested + RISK_BASE),
        ("sweep", "/dev/zero", "/dev/zero"),
        ("risk", "/dev/zero", "/dev/zero"),
        ("sweep", "2 MiB of comments", SWEEP_BASE + "#" * (2 << 20) + "\n"),
        ("risk", "not UTF-8", b"description = '\xff'\n" + RISK_BASE.encode()),
        ("sweep", "3 axes of 10^8 values", 'name = "h"\n' + grid),
        ("sweep", "EA/m up to 1e308 (unplottable)", SWEEP_BASE + "[axes.ea_m]\nvalues = [1e307, 1e308]\n"),
        ("sweep", "relative module .x:y", 'model = ".x:y"\n[axes.a]\nvalues = [1.0]\n'),
        ("sweep", "unregistered module (code on import)", 'model = "evil_mod:x"\n[axes.a]\nvalues = [1.0]\n'),
        ("risk", "seed = 2^63", "seed = 9223372036854775808\n" + RISK_BASE),
        ("risk", "chunk_size = 2.5", "chunk_size = 2.5\n" + RISK_BASE),
        ("risk", 'chunk_size = "abc"', 'chunk_size = "abc"\n' + RISK_BASE),
        ("risk", "keep = true", "keep = true\n" + RISK_BASE),
        ("risk", "description = {a = 1}", "description = {a = 1}\n" + RISK_BASE),
    ]
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=os.pathsep.join(
        [p for p in (os.environ.get("PYTHONPATH"), str(work)) if p]))
    oks = []
    print(f"\n{'file':6s} {'attack':38s} exit lines  peak MiB  s     verdict")
    for i, (command, what, content) in enumerate(attacks):
        if content == "/dev/zero":
            path = Path("/dev/zero")
        else:
            path = work / f"hostile-{i}.toml"
            path.write_bytes(content if isinstance(content, bytes) else content.encode())
        out, rss = work / f"out-{i}", work / f"rss-{i}"
        start = time.monotonic()
        p = subprocess.run([sys.executable, "-c", HOSTILE_CODE, str(rss), command, str(path),
                            "-o", str(out)], env=env, capture_output=True, text=True, timeout=600)
        seconds = time.monotonic() - start
        lines = [x for x in p.stderr.splitlines() if x.strip()]
        peak = int(rss.read_text()) / 1024 if rss.exists() else float("nan")
        ok = (p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr
              and str(path) in lines[0] and not out.exists() and not (work / "RAN").exists()
              and peak < 1024)
        oks.append(ok)
        print(f"{command:6s} {what:38s} {p.returncode:4d} {len(lines):5d} {peak:9.0f} {seconds:5.1f}  "
              f"{'clear refusal' if ok else 'FAILED: ' + p.stderr[-300:]!r}", flush=True)
    print(f"hostile files: {len(oks)} attacks, {sum(oks)} clear refusals (exit 2, one line naming "
          "the file, nothing written, no code run, peak memory < 1 GiB)")
    return oks
# ------------------------------------------------------------ output attacks (issue 27)
#
# Attacks on what lies *outside* the output: links planted at the store's lock and at
# the output and temporary names, a full disk, names too long for the file system,
# Ctrl-C / SIGTERM during the NetCDF write.  Each trial counts as a clear refusal
# (the expected exit status, one line on stderr naming the problem) and as nothing
# touched outside (every victim file byte-identical, nothing left at a temporary or a
# half-written final name).  Self-contained: they share only Campaign's paths,
# environment and random generator.

BIG_TOML = (TOML.replace('"campaign"', '"big"').replace('quantities = [', 'quantities = ["growth_rate", ')
            .replace("num = 13\n", "num = 200\n").replace("num = 280\n", "num = 500\n")
            .replace("num = 6\n", "num = 20\n"))
"""A sweep of 2·10^6 points whose NetCDF write takes seconds: the SIGINT attack's target."""

FULL_DISK_CODE = (
    "import errno, os, sys, tetherjax._sweep.engine as m; m.TILE_POINTS = 64 * 64; m.MAX_LAM_TILE = 64\n"
    "import tetherjax._sweep.store as s\n"
    "real, left = s._mark_done, [int(os.environ['TJ_FULL_AFTER'])]\n"
    "def full(path, index, counts):\n"
    "    if left[0] <= 0:\n"
    "        raise OSError(errno.ENOSPC, 'No space left on device')\n"
    "    left[0] -= 1\n"
    "    return real(path, index, counts)\n"
    "s._mark_done = full\n"
    "from tetherjax._cli.main import main; sys.exit(main())\n"
)
"""The CLI with a disk that fills after TJ_FULL_AFTER block markers (fault injection,
so that the attack runs unprivileged; as root a real tmpfs is attacked too)."""


class OutputAttacks:
    """The output attacks, tallied as (trials, clear refusals, nothing touched outside)."""

    def __init__(self, c: Campaign) -> None:
        self.c = c
        self.tally: dict[str, list[tuple[bool, bool]]] = {}
        self.victims = c.work / "victims"
        self.victims.mkdir(exist_ok=True)

    def victim(self, tag: str) -> tuple[Path, bytes]:
        data = os.urandom(64)
        path = self.victims / f"{tag}-{self.c.rng.randrange(1 << 30)}"
        path.write_bytes(data)
        return path, data

    def cli(self, *args: str, code: str = CODE, env=None) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", code, *args], env=env or self.c.env,
                              capture_output=True, text=True, timeout=900)

    def note(self, kind: str, refused: bool, untouched: bool, why: str) -> None:
        self.tally.setdefault(kind, []).append((refused, untouched))
        ok = refused and untouched
        if not ok:
            self.c.notes.append(f"{kind}: {why}")
        print(f"  {kind:13s} trial {len(self.tally[kind]):3d}: "
              + ("clear, untouched" if ok else f"FAILED {why}"), flush=True)

    @staticmethod
    def one_line(err: str, *words: str) -> bool:
        lines = [x for x in err.splitlines() if x.strip()]
        return len(lines) == 1 and "Traceback" not in err and all(w in lines[0] for w in words)

    # ------------------------------------------------------------------ trials

    def lock_link(self) -> None:
        """A link, folder, FIFO or hard link planted at STORE.lock: one line, exit 2,
        the target unchanged, no store made."""
        c = self.c
        store = c.fresh("lock")
        lock = store.with_name(store.name + ".lock")
        victim, data = self.victim("lock")
        how = c.rng.choice(["symlink to a file", "dangling symlink", "symlink to a folder",
                            "folder", "hard link", "fifo"])
        if how == "symlink to a file":
            os.symlink(victim, lock)
        elif how == "dangling symlink":
            os.symlink(self.victims / "missing", lock)
        elif how == "symlink to a folder":
            os.symlink(self.victims, lock)
        elif how == "folder":
            lock.mkdir()
        elif how == "hard link":
            os.link(victim, lock)
        else:
            os.mkfifo(lock)
        before = sorted(p.name for p in self.victims.iterdir())
        r = self.cli("sweep", str(c.toml), "--store", str(store), "--chunk-size", CHUNK,
                     "-o", str(c.work / "out"), "--quiet")
        refused = r.returncode == 2 and self.one_line(r.stderr, str(lock.name))
        untouched = (victim.read_bytes() == data and not store.exists()
                     and sorted(p.name for p in self.victims.iterdir()) == before)
        self.note("lock-link", refused, untouched, f"{how}: exit {r.returncode}, {r.stderr[-200:]!r}")

    def lock_spelling(self) -> None:
        """Two writers of one store, one through a symbolic link to it: they take the
        same lock, so the store ends identical to the reference and no lock is left."""
        c = self.c
        store = c.fresh("spelling")
        alias = store.with_name(store.name + "-alias.zarr")
        os.symlink(store.name, alias)
        first = c.start(store)
        deadline = time.monotonic() + 600
        while not store.exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # the alias resolves once the first writer has made the store
        second = c.start(alias)
        codes = [p.communicate(timeout=600) and p.returncode for p in (first, second)]
        same = all(x == 0 for x in codes) and c.identical(store)
        untouched = not alias.with_name(alias.name + ".lock").exists() and alias.is_symlink()
        self.note("lock-spelling", same, untouched, f"exit statuses {codes}")

    def output_links(self) -> None:
        """Links at NAME.nc / NAME.png and at the temporary names tetherjax used to
        use (.NAME.PID.tmp.SUFFIX, planted with the child's pid as soon as it
        starts): the sweep succeeds, the outputs are new plain files, every target
        is untouched."""
        c = self.c
        out = c.work / f"links-{c.rng.randrange(1 << 30)}"
        out.mkdir()
        victims = {name: self.victim("out") for name in ("nc", "png", "tnc", "tpng")}
        os.symlink(victims["nc"][0], out / "campaign.nc")
        if c.rng.random() < 0.5:
            os.symlink(victims["png"][0], out / "campaign.png")
        else:
            os.symlink(self.victims / "missing.png", out / "campaign.png")
        p = subprocess.Popen([sys.executable, "-c", CODE, "sweep", str(c.toml), "-o", str(out), "--quiet"],
                             env=c.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        os.symlink(victims["tnc"][0], out / f".campaign.{p.pid}.tmp.nc")
        os.symlink(victims["tpng"][0], out / f".campaign.{p.pid}.tmp.png")
        _, err = p.communicate(timeout=600)
        plain = all((out / n).is_file() and not (out / n).is_symlink() for n in ("campaign.nc", "campaign.png"))
        untouched = all(path.read_bytes() == data for path, data in victims.values())
        untouched &= not (self.victims / "missing.png").exists()
        self.note("output-links", p.returncode == 0 and plain, untouched,
                  f"exit {p.returncode}, plain outputs {plain}: {err[-200:]!r}")

    def full_disk(self) -> None:
        """The disk fills after a random number of blocks: one line naming the store,
        the space free and that rerunning resumes; the resumed store is identical."""
        c = self.c
        store = c.fresh("full")
        blocks = sum(1 for name in c.reference if name.startswith(".tetherjax/done/"))
        env = dict(c.env, TJ_FULL_AFTER=str(c.rng.randint(0, blocks - 1)))
        r = self.cli("sweep", str(c.toml), "--store", str(store), "--chunk-size", CHUNK,
                     "-o", str(c.work / "out"), "--quiet", code=FULL_DISK_CODE, env=env)
        refused = r.returncode == 2 and self.one_line(
            r.stderr, str(store), "No space left on device", "bytes free", "run the same command again")
        resumed = c.run(store)
        untouched = resumed.returncode == 0 and c.identical(store)
        self.note("full-disk", refused, untouched,
                  f"first exit {r.returncode} ({r.stderr[-200:]!r}), resume {resumed.returncode}")

    def full_tmpfs(self) -> None:
        """As root: a real tmpfs of random size for a store; the same checks."""
        c = self.c
        if os.geteuid() != 0 or not shutil.which("mount"):
            return
        mnt = Path(tempfile.mkdtemp(prefix="tj-full-", dir=c.work))
        size = c.rng.choice([48, 96, 160, 256])
        if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}k", "tmpfs", str(mnt)]).returncode:
            return
        try:
            store = mnt / "s.zarr"
            r = c.run(store)
            refused = r.returncode == 2 and self.one_line(r.stderr, str(store), "bytes free",
                                                          "run the same command again")
            subprocess.run(["mount", "-o", "remount,size=64m", str(mnt)], check=True)
            resumed = c.run(store)
            untouched = resumed.returncode == 0 and c.identical(store)
            self.note("full-tmpfs", refused, untouched,
                      f"{size} KiB: first exit {r.returncode} ({r.stderr[-200:]!r}), resume {resumed.returncode}")
        finally:
            subprocess.run(["umount", str(mnt)])
            mnt.rmdir()

    def long_name(self) -> None:
        """A sweep name or a store name near and beyond the file system's NAME_MAX: a
        name whose files (and temporaries) fit runs; one that does not is refused in
        one line before anything is computed (no output folder, no store)."""
        c = self.c
        limit = os.pathconf(c.work, "PC_NAME_MAX")
        length = c.rng.randint(limit - 40, limit + 60)
        out = c.work / f"long-{c.rng.randrange(1 << 30)}"
        if c.rng.random() < 0.5:  # the sweep's name
            name = "n" * length
            toml = out.with_suffix(".toml")
            toml.write_text(TOML.replace('"campaign"', f'"{name}"'))
            too_long = length + len(".png") > limit  # (its temporary is longer still)
            args = ["sweep", str(toml), "-o", str(out), "--quiet"]
            made = [out]
        else:  # the store's name
            store = c.work / ("s" * length)
            too_long = length + len(".lock") > limit  # (its creation folder is longer still)
            args = ["sweep", str(c.toml), "--store", str(store), "--chunk-size", CHUNK,
                    "-o", str(out), "--quiet"]
            made = [store, out]
        start = time.monotonic()
        r = self.cli(*args)
        seconds = time.monotonic() - start
        if r.returncode == 0:  # it fitted, temporaries included: ran to the end
            refused, untouched = not too_long, not too_long
        else:
            refused = r.returncode == 2 and self.one_line(r.stderr, "choose a shorter name")
            untouched = not any(os.path.lexists(m) for m in made)
        self.note("long-name", refused, untouched,
                  f"{length} bytes (limit {limit}): exit {r.returncode} after {seconds:.1f} s, "
                  f"{r.stderr[-200:]!r}")

    def signal_write(self) -> None:
        """SIGINT (or SIGTERM) at a random moment of the NetCDF write of a 2·10^6-point
        sweep: exit 130 (143) within seconds, one line, no temporary and no NAME.nc
        (or, if the signal came after its rename, while the map was drawn, a
        complete NAME.nc)."""
        c = self.c
        toml = c.work / "big.toml"
        toml.write_text(BIG_TOML)
        out = c.work / f"sig-{c.rng.randrange(1 << 30)}"
        out.mkdir()
        sig, code = c.rng.choice([(signal.SIGINT, 130), (signal.SIGINT, 130), (signal.SIGTERM, 143)])
        p = subprocess.Popen([sys.executable, "-m", "tetherjax", "sweep", str(toml), "-o", str(out), "--quiet"],
                             env=c.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 900
        while not list(out.glob(".big.*tmp.nc")) and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(c.rng.uniform(0.0, 1.0))
        p.send_signal(sig)
        sent = time.monotonic()
        try:
            _, err = p.communicate(timeout=60)
            hung = False
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
            hung = True
        seconds = time.monotonic() - sent
        left = sorted(x.name for x in out.iterdir())
        refused = not hung and p.returncode in (code, 0) and (p.returncode == 0 or self.one_line(err))
        # A signal after the NetCDF write (while the map is drawn) leaves NAME.nc,
        # complete; never a temporary or a half-written file.
        complete = left == [] or (left in (["big.nc"], ["big.nc", "big.png"]) and self.complete(out / "big.nc"))
        untouched = complete and (p.returncode != 0 or left == ["big.nc", "big.png"])
        self.note("signal-write", refused, untouched,
                  f"{signal.Signals(sig).name}: exit {p.returncode} after {seconds:.1f} s"
                  f"{' (HUNG)' if hung else ''}, left {left}, {err[-200:]!r}")

    @staticmethod
    def complete(nc: Path) -> bool:
        import xarray as xr

        try:
            with xr.open_dataset(nc) as ds:
                return ds.sizes == {"ea_m": 200, "lam": 500, "rho_cds_m": 20} and bool(ds.valid.any())
        except Exception:  # noqa: BLE001 - any failure to read it: not complete
            return False

    def report(self) -> None:
        if not self.tally:
            return
        print("\nattack         trials  clear  untouched")
        for kind, rows in self.tally.items():
            print(f"{kind:13s} {len(rows):7d} {sum(r for r, _ in rows):6d} {sum(u for _, u in rows):10d}")
        rows = [x for v in self.tally.values() for x in v]
        print(f"{'all':13s} {len(rows):7d} {sum(r for r, _ in rows):6d} {sum(u for _, u in rows):10d}")


OUTPUT_ATTACKS = {"lock-link": "lock_link", "lock-spelling": "lock_spelling",
                  "output-links": "output_links", "full-disk": "full_disk",
                  "full-tmpfs": "full_tmpfs", "long-name": "long_name",
                  "signal-write": "signal_write"}
"""--only names of the output attacks and their methods."""


def run_output_attacks(c: Campaign, only: set[str], trials: int) -> OutputAttacks:
    attacks = OutputAttacks(c)
    for kind, method in OUTPUT_ATTACKS.items():
        if kind in only or "outputs" in only:
            for _ in range(trials if kind != "signal-write" else max(1, trials // 2)):
                getattr(attacks, method)()
    return attacks
HANG_CASES = {
    # issue 27.15: programs that blocked for ever at 0 % CPU in jaxlib's batched LAPACK
    # kernels (two independent calls on the 2-thread pool) before they were LAPACK-free.
    "criticality 1000x100": (
        "p = tj.Params.paper(ea_m=jnp.geomspace(0.5, 200.0, 1000)[:, None], "
        "rho_cds_m=jnp.geomspace(1e-10, 1.5e-8, 100)[None, :])\n"
        "out = tj.criticality(p, 'lam', 1e-8, 1e-2)"
    ),
    "reel is_stable 1e6": (
        "p = tj.models.reel.params(lam=jnp.geomspace(1e-6, 1e-3, 1_000_000), k_v=1.0)\n"
        "out = tj.models.reel.is_stable(p)"
    ),
    "reel find_boundary 1e3": (
        "p = tj.models.reel.params(lam=jnp.geomspace(1e-6, 1e-3, 1000))\n"
        "out = tj.models.reel.find_boundary(p, 'k_v', 1.0, 1000.0).value"
    ),
}


def extreme_values(n: int = 200_000, seeds: int = 3, seed: int = 11) -> list[bool]:
    """Issue 27 item 4: points drawn log-uniformly over the whole valid domain of the
    Note's groups (tests/domain.py's extreme_params: EA/m up to 1.7e308 N/kg, drag and
    λ down to 1e-290 of their scales, edges included).  A trial counts as identical
    when, sample by sample, the risk verdict is is_stable's, the steady state is the
    equilibrium's, λ* is finite wherever a stable λ-interval exists (and NaN
    elsewhere), and no kernel returns a finite number where valid is False.  Also the
    issue's own example: P(unstable) of stiff tethers (EA/m ~ U(1e298, 4e299))."""
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import tetherjax as tj
    from tests.domain import extreme_params
    from tetherjax._risk.problem import verdict

    oks = []
    print(f"\nextreme values: {seeds} draws of {n:,} points over the whole valid domain")
    for s in range(seeds):
        p = extreme_params(np.random.default_rng(seed + s), n)
        v = verdict(p)
        valid = np.asarray(tj.equilibrium(p).valid)
        stable = np.asarray(tj.is_stable(p))
        lam_star = np.asarray(tj.lambda_crit(p))
        has = np.asarray(tj.stability_interval(p).nonempty) & valid
        wrong_verdict = int(np.sum(np.asarray(v.unstable) != ~stable))
        wrong_steady = int(np.sum(np.asarray(v.steady) != valid))
        missing = int(np.sum(~np.isfinite(lam_star[has])))
        invented = int(np.sum(np.isfinite(lam_star[~valid])) + np.sum(np.isfinite(np.asarray(tj.growth_rate(p))[~valid])))
        ok = wrong_verdict == wrong_steady == missing == invented == 0
        oks.append(ok)
        print(f"  draw {s}: verdict != is_stable {wrong_verdict}, steady != valid {wrong_steady}, "
              f"λ* missing where it exists {missing}, finite where no steady state {invented}"
              f"  -> {'identical' if ok else 'FAILED'}", flush=True)
    r = tj.risk({"ea_m": tj.Uniform(1e298, 4e299)}, {"rho_cds_m": 2e-9, "lam": 1.5e-5}, samples=5000)
    every = bool(np.all(np.asarray(tj.is_stable(tj.Params.paper(ea_m=np.geomspace(1e298, 4e299, 64),
                                                                  rho_cds_m=2e-9, lam=1.5e-5)))))
    ok = r.probability == 0.0 and r.no_steady_state == 0.0 and every
    oks.append(ok)
    print(f"  stiff tethers, EA/m ~ U(1e298, 4e299): P = {r.probability:g}, no steady state "
          f"{r.no_steady_state:g}, is_stable everywhere {every} -> {'identical' if ok else 'FAILED'}")
    return oks


def hang_watchdog(repeats: int = 2, timeout: float = 600.0) -> list[bool]:
    """Each of HANG_CASES in a fresh process, evaluated ``repeats`` times, under a
    ``timeout`` watchdog: True where it ended (a hang is a timeout at ~0 % CPU)."""
    oks = []
    for name, body in HANG_CASES.items():
        code = (
            "import time, jax, jax.numpy as jnp\njax.config.update('jax_enable_x64', True)\n"
            "import tetherjax as tj\n"
            f"for _ in range({repeats}):\n    t = time.perf_counter()\n"
            + "".join(f"    {line}\n" for line in body.splitlines())
            + "    jax.block_until_ready(out)\n    print(f'{time.perf_counter() - t:.1f}')\n"
        )
        start = time.monotonic()
        try:
            done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                  timeout=timeout, env=dict(os.environ, TETHERJAX_CACHE_DIR="off"))
            ok = done.returncode == 0
            detail = f"runs {', '.join(done.stdout.split())} s" if ok else done.stderr.strip()[-300:]
        except subprocess.TimeoutExpired:
            ok, detail = False, f"no end within {timeout:.0f} s (hang)"
        print(f"hang watchdog: {name}: {'ended' if ok else 'FAILED'} in {time.monotonic() - start:.0f} s; {detail}")
        oks.append(ok)
    return oks


def _rank(work: Path, toml: Path, rank: int, port: int, timeout: float) -> subprocess.Popen:
    env = dict(os.environ, JAX_PLATFORMS="cpu", TETHERJAX_CACHE_DIR="off", MPLBACKEND="Agg",
               JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2",
               JAX_PROCESS_ID=str(rank), XLA_FLAGS="--xla_force_host_platform_device_count=1")
    args = ["sweep", str(toml), "--distributed", "--distributed-timeout", f"{timeout:g}",
            "--store", str(work / "mh.zarr"), "--chunk-size", "5000", "-o", str(work / f"out{rank}")]
    return subprocess.Popen([sys.executable, "-m", "tetherjax", *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def peer_death(trials: int = 4, timeout: float = 10.0, seed: int = 27) -> list[bool]:
    """Issue 27.12 on 127.0.0.1: two processes of a ``--distributed`` store sweep; one
    (with its supervised child) gets SIGKILL at a random moment after both joined.  A
    trial passes when the survivor ends with exit 1 and ONE line within ``timeout`` +
    60 s and the same command on both processes then completes the store.  One more
    trial starts a rank alone: one line within ``timeout`` + 60 s."""
    from tetherjax._sweep.store import store_status

    rng = random.Random(seed)
    oks = []
    toml_text = TOML.replace("num = 280", "num = 1400")
    for trial in range(trials):
        with tempfile.TemporaryDirectory(prefix="tj-peers-") as tmp:
            work = Path(tmp)
            toml = work / "mh.toml"
            toml.write_text(toml_text)
            port = _free_port()
            ranks = [_rank(work, toml, r, port, timeout) for r in (0, 1)]
            while not (work / "mh.zarr" / "valid").exists() and ranks[0].poll() is None:
                time.sleep(0.1)
            time.sleep(rng.uniform(0.0, 4.0))
            victim = rng.choice((0, 1))
            os.killpg(ranks[victim].pid, signal.SIGKILL)
            ranks[victim].communicate()
            killed = time.monotonic()
            survivor = ranks[1 - victim]
            try:
                _, err = survivor.communicate(timeout=timeout + 60)
            except subprocess.TimeoutExpired:
                os.killpg(survivor.pid, signal.SIGKILL)
                _, err = survivor.communicate()
            waited = time.monotonic() - killed
            lines = [line for line in err.splitlines() if line.strip()]
            one_line = survivor.returncode == 1 and len(lines) == 1 and "peer process" in err
            port = _free_port()
            again = [_rank(work, toml, r, port, 120.0) for r in (0, 1)]
            resumed = all(c.communicate(timeout=900) is not None and c.returncode == 0 for c in again)
            complete = resumed and store_status(work / "mh.zarr").complete
            ok = one_line and complete
            print(f"peer death {trial + 1}: rank {victim} killed; survivor exit {survivor.returncode} "
                  f"after {waited:.1f} s, {len(lines)} line(s); resumed to complete: {complete}")
            oks.append(ok)
    with tempfile.TemporaryDirectory(prefix="tj-alone-") as tmp:
        work = Path(tmp)
        (work / "mh.toml").write_text(toml_text)
        start = time.monotonic()
        alone = _rank(work, work / "mh.toml", 0, _free_port(), timeout)
        _, err = alone.communicate(timeout=timeout + 300)
        lines = [line for line in err.splitlines() if line.strip()]
        ok = alone.returncode == 1 and len(lines) == 1 and "did not join" in err
        print(f"rank alone: exit {alone.returncode} after {time.monotonic() - start:.1f} s "
              f"(start-up included), {len(lines)} line(s)")
        oks.append(ok)
    return oks


def cluster_kills(work: Path, trials: int = 8, seed: int = 24) -> list[bool]:
    """Issue 24: see the module docstring (kind ``cluster``)."""
    from distributed import Client, LocalCluster

    from tetherjax._cluster.client import TASK_THREADS, _worker_plugin
    from tetherjax._sweep.file import run_sweep_file

    rng = random.Random(seed)
    toml = work / "cluster.toml"
    toml.write_text(TOML)
    reference = work / "cluster-ref.zarr"
    run_sweep_file(toml, work / "out", quiet=True, store=reference, chunk_size=int(CHUNK))
    expected = files(reference)
    from tetherjax._sweep.store import store_status

    n_blocks = store_status(reference).n_blocks
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    oks = []
    with LocalCluster(n_workers=2, threads_per_worker=TASK_THREADS, dashboard_address=None) as lc, \
            Client(lc) as client:
        client.register_plugin(_worker_plugin(2), name="tetherjax-pin-cores")
        for trial in range(trials):
            store = work / f"cluster-{trial}.zarr"
            args = [sys.executable, "-m", "tetherjax", "sweep", str(toml), "--store", str(store),
                    "--chunk-size", CHUNK, "--scheduler", lc.scheduler_address, "--quiet",
                    "-o", str(work / "out")]
            child = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            done = store / ".tetherjax" / "done"
            target = rng.randint(1, n_blocks // 2)  # kill with most blocks still to do

            def marked() -> int:
                return sum(1 for f in done.iterdir() if f.name.isdigit()) if done.is_dir() else 0

            while child.poll() is None and marked() < target:
                time.sleep(0.001)
            victim = rng.choice(("worker", "client"))
            at = marked()
            if victim == "worker":
                os.kill(rng.choice(sorted(client.run(os.getpid).values())), signal.SIGKILL)
                _, err = child.communicate(timeout=600)
                code = child.returncode
            else:
                child.kill()
                child.communicate()
                again = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
                code, err = again.returncode, again.stderr
            client.wait_for_workers(2, timeout=120)
            identical = files(store) == expected
            verified = subprocess.run([sys.executable, "-m", "tetherjax", "verify", str(store)],
                                      env=env, capture_output=True).returncode == 0
            ok = code == 0 and identical and verified
            print(f"  cluster  trial {trial + 1:3d}: {victim} killed with {at} of {n_blocks} blocks marked; "
                  f"exit {code}, identical {identical}, verify {'ok' if verified else 'FAILED'}"
                  + ("" if ok else f" ({err.strip()[-300:]})"), flush=True)
            oks.append(ok)
    return oks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=12)
    ap.add_argument("--terms", type=int, default=6)
    ap.add_argument("--writers", type=int, default=4)
    ap.add_argument("--damage", type=int, default=14)
    ap.add_argument("--metadata", type=int, default=51)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--outputs", type=int, default=6,
                    help="trials of each output attack (signal-write: half as many)")
    ap.add_argument("--cluster", type=int, default=8, help="trials of the Dask cluster kills")
    ap.add_argument("--only", default="kill,term,writers,damage,metadata,disk,files,outputs,extremes,hangs,peers,cluster",
                    help="comma-separated kinds of trial to run ('outputs': every output "
                    f"attack, or some of {', '.join(OUTPUT_ATTACKS)})")
    args = ap.parse_args()
    only = set(args.only.split(","))
    if "files" in only:
        with tempfile.TemporaryDirectory(prefix="tj-files-") as work:
            hostile_files(Path(work))
        if only == {"files"}:
            return
    for kind in ("kills", "terms", "writers", "damage", "metadata"):
        if kind.rstrip("s") not in only and kind not in only:
            setattr(args, kind, 0)
    with tempfile.TemporaryDirectory(prefix="tj-campaign-") as work:
        c = Campaign(Path(work), args.seed)
        c.reference_run()
        for _ in range(args.kills):
            c.kill(signal.SIGKILL, "kill")
        for _ in range(args.terms):
            c.kill(signal.SIGTERM, "term")
        for _ in range(args.writers):
            c.writers()
        for _ in range(args.damage):
            c.damage()
        for _ in range(args.metadata):
            c.metadata()
        if "disk" in only:
            c.disk()
        if "extremes" in only:
            c.results["extremes"] = extreme_values()
        if "hangs" in only:
            c.results["hangs"] = hang_watchdog()
        if "peers" in only:
            c.results["peers"] = peer_death()
        if "cluster" in only:
            c.results["cluster"] = cluster_kills(Path(work), args.cluster)
        attacks = run_output_attacks(c, only, args.outputs)
        print("\nkind      trials  identical")
        for kind, oks in c.results.items():
            print(f"{kind:8s} {len(oks):7d} {sum(oks):10d}")
        total = [x for oks in c.results.values() for x in oks]
        print(f"all      {len(total):7d} {sum(total):10d}")
        for kind, (tried, detected, refused) in c.counts.items():
            print(f"{kind}: {tried} corruptions tried, {detected} named by verify, "
                  f"{refused} refused by resume (one line, store unchanged)")
        if c.early_terms:
            print(f"note: {c.early_terms} SIGTERM(s) arrived during start-up, before main() "
                  "installs its handler (default action, nothing written); sent again")
        attacks.report()
        for note in c.notes:
            print("note:", note)


if __name__ == "__main__":
    main()
