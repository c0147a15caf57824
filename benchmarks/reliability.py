"""Adversarial reliability campaign for store sweeps and outputs (issue 11).

Not a test (it takes minutes): a script that attacks `tetherjax sweep --store` the
way a cluster, a user or a full disk would, and counts how often the store ends
byte-identical to the store of one uninterrupted run.

    python benchmarks/reliability.py [--kills 12] [--terms 6] [--writers 4] [--damage 12]

Trials:
  kill     SIGKILL at a random moment (possibly several times), then resume
  term     SIGTERM at a random moment: exit status 143, one line, then resume
  writers  2 or 3 processes start the same new store at once
  damage   a finished store with chunks deleted / overwritten / truncated, markers
           edited / unparseable / stray: `tetherjax verify` must flag it, resume
           must repair it
  disk     a real 1-MiB tmpfs (needs root; skipped otherwise): NetCDF output and a
           store that do not fit; one line + exit 2, nothing at the final name; the
           store resumes to identical once the disk is grown
  outputs  (issue 27; --outputs N trials each) lock-link: a symlink (to a file, a
           folder, nowhere), folder, FIFO or hard link at STORE.lock; lock-spelling:
           a second writer through a symlink to the store; output-links: links at
           NAME.nc, NAME.png and the old temporary names; full-disk: the disk fills
           after a random number of blocks (fault injection), then resume;
           full-tmpfs: a real tmpfs of random size (root only); long-name: sweep and
           store names around NAME_MAX; signal-write: SIGINT/SIGTERM during the
           NetCDF write.  Each must be a clear refusal (exit status, one line) or a
           correct run, with every file outside the output untouched.
Every comparison is of every file of the store, byte for byte (the lock file is
never left behind either).
"""

from __future__ import annotations

import argparse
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

    def record(self, kind: str, ok: bool, note: str = "") -> None:
        self.results.setdefault(kind, []).append(ok)
        if not ok:
            self.notes.append(f"{kind}: {note}")
        print(f"  {kind:8s} trial {len(self.results[kind]):3d}: {'identical' if ok else 'FAILED ' + note}",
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=12)
    ap.add_argument("--terms", type=int, default=6)
    ap.add_argument("--writers", type=int, default=4)
    ap.add_argument("--damage", type=int, default=14)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--outputs", type=int, default=6,
                    help="trials of each output attack (signal-write: half as many)")
    ap.add_argument("--only", default="kill,term,writers,damage,disk,outputs",
                    help="comma-separated kinds of trial to run ('outputs': every output "
                    f"attack, or some of {', '.join(OUTPUT_ATTACKS)})")
    args = ap.parse_args()
    only = set(args.only.split(","))
    for kind in ("kills", "terms", "writers", "damage"):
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
        if "disk" in only:
            c.disk()
        attacks = run_output_attacks(c, only, args.outputs)
        print("\nkind      trials  identical")
        for kind, oks in c.results.items():
            print(f"{kind:8s} {len(oks):7d} {sum(oks):10d}")
        total = [x for oks in c.results.values() for x in oks]
        print(f"all      {len(total):7d} {sum(total):10d}")
        if c.early_terms:
            print(f"note: {c.early_terms} SIGTERM(s) arrived during start-up, before main() "
                  "installs its handler (default action, nothing written); sent again")
        attacks.report()
        for note in c.notes:
            print("note:", note)


if __name__ == "__main__":
    main()
