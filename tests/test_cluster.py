"""Store sweeps on a Dask cluster (issue 24): a LocalCluster of 2 worker processes
writes a store identical, file for file and byte for byte, to the in-process sweep's,
also when a worker is SIGKILLed in the middle of the run and when the client itself
is killed and the run started again; ``tetherjax verify`` passes on each.  Bounded in
time (a killed client runs in a subprocess under ``timeout=``); loopback only."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import tetherjax as tj
from tetherjax._cluster import client as cluster
from tetherjax._sweep.store import DONE, verify_store

distributed = pytest.importorskip("distributed")

AXES = {
    "lam": np.geomspace(1e-7, 1e-3, 61),
    "ea_m": np.geomspace(0.3, 200.0, 23),
    "rho_cds_m": np.array([1e-11, 1e-9, 4e-9, 2e-8]),
}
QUANTITIES = ["stable", "growth_rate", "lambda_crit", "X"]
CHUNK = 256  # ~60 blocks: a kill lands while most are still to do
BOUND_S = 240


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=cluster.TASK_THREADS, processes=True,
                                  dashboard_address=None) as lc, distributed.Client(lc) as c:
        yield c


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "s.zarr"
    tj.sweep(AXES, quantities=QUANTITIES, store=path, chunk_size=CHUNK, quiet=True)
    return path


def _files(store: Path) -> dict[str, bytes]:
    return {str(p.relative_to(store)): p.read_bytes()
            for p in sorted(store.rglob("*")) if p.is_file()}


def _assert_same_store(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    different = [k for k in fa if fa[k] != fb[k]]
    assert different == []
    result = verify_store(b)
    assert result.ok and result.complete


def test_cluster_store_is_the_in_process_store_byte_for_byte(client, reference, tmp_path):
    path = tmp_path / "c.zarr"
    ds = tj.sweep(AXES, quantities=QUANTITIES, store=path, chunk_size=CHUNK, quiet=True,
                  client=client)
    _assert_same_store(reference, path)
    assert float(ds.growth_rate.max()) == float(tj.open_store(reference).growth_rate.max())
    # Started again on a complete store: nothing is submitted, nothing changes.
    before = _files(path)
    tj.sweep(AXES, quantities=QUANTITIES, store=path, chunk_size=CHUNK, quiet=True, client=client)
    assert _files(path) == before


def _markers(path: Path) -> int:
    folder = path / DONE
    return sum(1 for p in folder.iterdir() if p.name.isdigit()) if folder.is_dir() else 0


def test_a_worker_killed_mid_run_leaves_an_identical_store(client, reference, tmp_path):
    path = tmp_path / "k.zarr"
    outcome: dict[str, object] = {}

    def run():
        try:
            tj.sweep(AXES, quantities=QUANTITIES, store=path, chunk_size=CHUNK, quiet=True,
                     client=client)
        except BaseException as exc:  # noqa: BLE001 (reported below)
            outcome["error"] = exc

    pids = client.run(os.getpid)
    victim = sorted(pids.values())[0]
    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + BOUND_S
    while _markers(path) < 2 and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.002)
    killed_at = _markers(path)
    os.kill(victim, signal.SIGKILL)
    thread.join(BOUND_S)
    assert not thread.is_alive()
    assert "error" not in outcome, outcome.get("error")
    assert killed_at < 40  # the kill landed with most of the ~60 blocks still to do
    _assert_same_store(reference, path)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker


CHILD = """
import sys, numpy as np, tetherjax as tj
from distributed import Client
axes = {axes}
with Client(sys.argv[1]) as c:
    tj.sweep(axes, quantities={quantities}, store=sys.argv[2], chunk_size={chunk}, quiet=True, client=c)
"""


def test_a_killed_client_then_a_rerun_leaves_an_identical_store(client, reference, tmp_path):
    path = tmp_path / "kc.zarr"
    axes = "{" + ", ".join(f"{n!r}: np.array({a.tolist()!r})" for n, a in AXES.items()) + "}"
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(axes=axes, quantities=QUANTITIES, chunk=CHUNK))
    child = subprocess.Popen([sys.executable, str(script), client.scheduler.address, str(path)],
                             env=dict(os.environ, JAX_PLATFORMS="cpu"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + BOUND_S
    while _markers(path) < 3 and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.002)
    child.kill()
    child.wait(30)
    assert _markers(path) >= 3
    # Tasks of the killed client may still be finishing on the workers: they write
    # the same bytes.  The same call again completes the store.
    tj.sweep(AXES, quantities=QUANTITIES, store=path, chunk_size=CHUNK, quiet=True, client=client)
    time.sleep(1.0)  # let any task of the killed client finish its block
    _assert_same_store(reference, path)


def test_cli_scheduler_address_gives_the_same_store(client, tmp_path):
    toml = tmp_path / "c.toml"
    toml.write_text(
        'name = "c"\nquantities = ' + repr(QUANTITIES).replace("'", '"') + "\n"
        + "".join(f"[axes.{n}]\nvalues = {a.tolist()!r}\n" for n, a in AXES.items()))
    from tetherjax._cli.main import main

    common = ["sweep", str(toml), "--chunk-size", str(CHUNK), "--quiet", "-o", str(tmp_path / "out")]
    assert main(common + ["--store", str(tmp_path / "here.zarr")]) == 0
    assert main(common + ["--store", str(tmp_path / "cli.zarr"),
                          "--scheduler", client.scheduler.address]) == 0
    _assert_same_store(tmp_path / "here.zarr", tmp_path / "cli.zarr")


PHYSICAL = """
name = "phys"
quantities = ["stable", "growth_rate", "margin"]
[atmosphere]
model = "exponential"
preset = "note"
[axes.altitude]
start = 200e3
stop = 400e3
num = 9
[axes.tether_diameter]
start = 1e-3
stop = 8e-3
num = 7
spacing = "log"
"""


def test_physical_sweep_on_the_cluster_equals_in_process(client, tmp_path):
    from tetherjax._sweep.file import run_sweep_file

    toml = tmp_path / "phys.toml"
    toml.write_text(PHYSICAL)
    a = run_sweep_file(toml, tmp_path / "oa", quiet=True, store=tmp_path / "a.zarr", chunk_size=16)
    b = run_sweep_file(toml, tmp_path / "ob", quiet=True, store=tmp_path / "b.zarr", chunk_size=16,
                       client=client)
    assert a.dataset.load().identical(b.dataset.load())
    _assert_same_store(tmp_path / "a.zarr", tmp_path / "b.zarr")


@pytest.mark.parametrize("bad, message", [
    ("local:0", "local:N with N ≥ 1"),
    ("local:two", "local:N with N ≥ 1"),
    (3, "must be a dask.distributed.Client"),
])
def test_bad_clients_are_refused_with_one_line(bad, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        tj.sweep(AXES, quantities=["stable"], store=tmp_path / "x.zarr", client=bad)
    assert not (tmp_path / "x.zarr").exists()


def test_client_needs_a_store_and_excludes_lazy(client, tmp_path):
    with pytest.raises(ValueError, match="client= needs store="):
        tj.sweep(AXES, quantities=["stable"], client=client)
    with pytest.raises(ValueError, match="lazy=True"):
        tj.sweep(AXES, quantities=["stable"], store=tmp_path / "y.zarr", client=client, lazy=True)


def test_workers_with_another_tetherjax_are_named():
    infos = {"tcp://a:1": {"tetherjax": "0.1.0"}, "tcp://b:2": {"tetherjax": "0.0.9"},
             "tcp://c:3": ModuleNotFoundError("No module named 'tetherjax'")}
    problems = cluster.version_problems(infos, {"tetherjax": "0.1.0"})
    assert problems == ["tcp://b:2 has tetherjax 0.0.9",
                        "tcp://c:3 cannot import tetherjax (ModuleNotFoundError(\"No module named 'tetherjax'\"))"]


def test_cli_refuses_scheduler_without_store(tmp_path, capsys):
    from tetherjax._cli.main import main

    toml = tmp_path / "c.toml"
    toml.write_text('name = "c"\n[axes.lam]\nvalues = [1e-5, 1e-4]\n')
    assert main(["sweep", str(toml), "--scheduler", "local:2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scheduler needs --store" in err[0]


def test_a_lazy_sweep_computes_on_the_cluster_with_the_eager_values(client):
    eager = tj.sweep(AXES, quantities=QUANTITIES, quiet=True)
    lazy = tj.sweep(AXES, quantities=QUANTITIES, quiet=True, lazy=True, chunk_size=CHUNK)
    computed = client.compute(lazy).result()  # on the cluster's workers
    for q in eager.data_vars:
        assert np.array_equal(computed[q].values, eager[q].values, equal_nan=True), q


@pytest.mark.parametrize("method", ["mc", "importance"])
def test_risk_on_the_cluster_is_the_in_process_run_bit_for_bit(client, method):
    d = {"lam": tj.Uniform(1e-5, 3e-5), "ea_m": tj.Normal(20.0, 1.0)}
    n = 2**21 + 4097  # three segments, the last one short
    here = tj.risk(d, samples=n, method=method)
    there = tj.risk(d, samples=n, method=method, client=client)
    assert there.probability == here.probability and 0.3 < here.probability < 0.5
    assert there.interval == here.interval
    assert there.unstable_samples == here.unstable_samples
    assert there.effective_samples == here.effective_samples
    assert np.array_equal(there.histogram, here.histogram)


@pytest.mark.slow  # compiles the criticality map in the test and in each worker: ~80 s
def test_criticality_map_on_the_cluster_is_the_in_process_map_bit_for_bit(client, monkeypatch):
    import jax
    import jax.numpy as jnp

    from tetherjax._criticality import map as cmap

    monkeypatch.setattr(cmap, "MAP_BLOCK_POINTS", 40)  # several row blocks, the last padded
    p = tj.Params(lam=jnp.float64(1e-5), ea_m=jnp.float64(20.0), rho_cds_m=jnp.float64(2e-9))
    xv, yv = np.geomspace(1e-10, 1.5e-8, 9), np.geomspace(0.5, 200.0, 23)
    here = cmap.criticality_map(p, "rho_cds_m", xv, "ea_m", yv)
    there = cmap.criticality_map(p, "rho_cds_m", xv, "ea_m", yv, client=client)
    for a, b in zip(jax.tree.leaves(here), jax.tree.leaves(there)):
        assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    assert here.criticality.l1.shape == (23, 9) and np.isfinite(here.criticality.l1).mean() > 0.5


def test_without_dask_client_and_lazy_say_what_to_install(monkeypatch, tmp_path):
    for name in ("distributed", "dask", "dask.array"):
        monkeypatch.setitem(sys.modules, name, None)  # import fails as if not installed
    with pytest.raises(ImportError, match=r"pip install 'tetherjax\[cluster\]'"):
        tj.sweep(AXES, quantities=["stable"], store=tmp_path / "z.zarr", client=object())
    with pytest.raises(ImportError, match=r"pip install 'tetherjax\[cluster\]'"):
        tj.sweep(AXES, quantities=["stable"], lazy=True)
    assert not (tmp_path / "z.zarr").exists()


def test_a_model_sweep_on_the_cluster_is_the_in_process_store_byte_for_byte(client, tmp_path):
    from tetherjax.models import note

    axes = {"lam": np.geomspace(1e-6, 1e-3, 40), "ea_m": np.geomspace(1.0, 1e3, 30)}
    kw = dict(quantities=["stable", "hopf"], model=note, chunk_size=64, quiet=True)
    tj.sweep(axes, store=tmp_path / "here.zarr", **kw)
    tj.sweep(axes, store=tmp_path / "there.zarr", client=client, **kw)
    _assert_same_store(tmp_path / "here.zarr", tmp_path / "there.zarr")
