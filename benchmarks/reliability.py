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
  hangs    the programs of issue 27.15 that deadlocked in jaxlib's batched LAPACK
           (a 1000 x 100 criticality map, a 1e6-point reel is_stable, a 1e3-point reel
           boundary search), each in a fresh process under a 600 s watchdog
           ("identical" counts the runs that ended)
  peers    two --distributed processes on 127.0.0.1, one SIGKILLed at a random
           moment: the other ends with one line (exit 1), both resume the store to
           complete; and a rank started alone times out with one line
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=12)
    ap.add_argument("--terms", type=int, default=6)
    ap.add_argument("--writers", type=int, default=4)
    ap.add_argument("--damage", type=int, default=14)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--only", default="kill,term,writers,damage,disk,hangs,peers",
                    help="comma-separated kinds of trial to run")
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
        if "hangs" in only:
            c.results["hangs"] = hang_watchdog()
        if "peers" in only:
            c.results["peers"] = peer_death()
        print("\nkind      trials  identical")
        for kind, oks in c.results.items():
            print(f"{kind:8s} {len(oks):7d} {sum(oks):10d}")
        total = [x for oks in c.results.values() for x in oks]
        print(f"all      {len(total):7d} {sum(total):10d}")
        if c.early_terms:
            print(f"note: {c.early_terms} SIGTERM(s) arrived during start-up, before main() "
                  "installs its handler (default action, nothing written); sent again")
        for note in c.notes:
            print("note:", note)


if __name__ == "__main__":
    main()
