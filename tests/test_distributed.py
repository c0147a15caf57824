"""Multi-process runs on 127.0.0.1 (issue 27.12): a rank started alone times out with
one line, a lost peer ends the others with one line, and the store then resumes.
Bounded in time: the processes run under ``timeout=``; loopback only."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from tetherjax._sweep.store import store_status

TOML = """
name = "mh"
quantities = ["stable", "lambda_crit", "X"]
[axes.lam]
start = 1e-7
stop = 1e-3
num = 1400
spacing = "log"
[axes.ea_m]
start = 0.3
stop = 200.0
num = 40
spacing = "log"
[axes.rho_cds_m]
values = [1e-11, 1e-9, 4e-9, 2e-8]
"""
BOUND_S = 300


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank(tmp_path, rank: int, port: int, count: int = 2, timeout: str = "10") -> subprocess.Popen:
    env = dict(os.environ, JAX_PLATFORMS="cpu", TETHERJAX_CACHE_DIR="off", MPLBACKEND="Agg",
               JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES=str(count),
               JAX_PROCESS_ID=str(rank), XLA_FLAGS="--xla_force_host_platform_device_count=1")
    args = ["sweep", str(tmp_path / "mh.toml"), "--distributed", "--distributed-timeout", timeout,
            "--store", str(tmp_path / "mh.zarr"), "--chunk-size", "5000", "-o", str(tmp_path / f"out{rank}")]
    return subprocess.Popen([sys.executable, "-m", "tetherjax", *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


@pytest.mark.slow
def test_a_rank_started_alone_times_out_with_one_line(tmp_path):
    (tmp_path / "mh.toml").write_text(TOML)
    child = _rank(tmp_path, 0, _port(), timeout="5")
    out, err = child.communicate(timeout=BOUND_S)
    assert child.returncode == 1, err
    assert _lines(err) == [_lines(err)[0]] and "did not join within 5 s" in err, err
    assert "Check failure" not in err and "@ 0x" not in err


@pytest.mark.slow
def test_a_lost_peer_ends_the_other_with_one_line_and_the_store_resumes(tmp_path):
    (tmp_path / "mh.toml").write_text(TOML)
    port = _port()
    ranks = [_rank(tmp_path, r, port) for r in (0, 1)]
    deadline = time.monotonic() + BOUND_S
    while not (tmp_path / "mh.zarr" / "valid").exists():  # both joined, rank 0 made the store
        assert time.monotonic() < deadline and ranks[0].poll() is None
        time.sleep(0.2)
    os.killpg(ranks[1].pid, signal.SIGKILL)  # rank 1 and its supervised child
    ranks[1].communicate()
    out, err = ranks[0].communicate(timeout=BOUND_S)
    assert ranks[0].returncode == 1, err
    assert len(_lines(err)) == 1 and "a peer process of the multi-host run was lost" in err, err
    assert "resume" in err and "Check failure" not in err
    status = store_status(tmp_path / "mh.zarr")
    assert not status.complete
    port = _port()
    again = [_rank(tmp_path, r, port, timeout="60") for r in (0, 1)]
    for child in again:
        _, err = child.communicate(timeout=BOUND_S)
        assert child.returncode == 0, err
    assert store_status(tmp_path / "mh.zarr").complete


def test_the_timeout_is_checked(tmp_path, capsys):
    from tetherjax._cli.main import main

    (tmp_path / "mh.toml").write_text(TOML)
    code = main(["sweep", str(tmp_path / "mh.toml"), "--distributed", "--distributed-timeout", "-1",
                 "--store", str(tmp_path / "s.zarr")])
    assert code == 2
    err = capsys.readouterr().err
    assert len(_lines(err)) == 1 and "distributed timeout" in err and "-1" in err
    assert not (tmp_path / "s.zarr").exists()
