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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=12)
    ap.add_argument("--terms", type=int, default=6)
    ap.add_argument("--writers", type=int, default=4)
    ap.add_argument("--damage", type=int, default=14)
    ap.add_argument("--metadata", type=int, default=51)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--only", default="kill,term,writers,damage,metadata,disk,files",
                    help="comma-separated kinds of trial to run")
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
        for note in c.notes:
            print("note:", note)


if __name__ == "__main__":
    main()
