"""The console script's launcher (tetherjax_cli): SIGTERM handled before the package
and JAX load, and XLA's own log lines kept off the terminal unless --verbose."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import tetherjax_cli

LAUNCH = [sys.executable, "-c", "import sys, tetherjax_cli; sys.exit(tetherjax_cli.main())"]


def test_sigterm_while_the_package_loads_ends_in_one_line(tmp_path):
    env = {**os.environ, "TETHERJAX_CACHE_DIR": "off"}
    proc = subprocess.Popen(LAUNCH + ["point", "--lam", "1.5e-4"], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(0.3)  # the interpreter is up; `import tetherjax` (JAX) takes longer
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, (proc.returncode, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "SIGTERM" in lines[0] and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_xla_logging_is_quiet_unless_verbose(monkeypatch):
    monkeypatch.delenv("TF_CPP_MIN_LOG_LEVEL", raising=False)
    tetherjax_cli.quiet_xla(["sweep", "f.toml"])
    assert os.environ["TF_CPP_MIN_LOG_LEVEL"] == tetherjax_cli.QUIET_XLA_LEVEL
    monkeypatch.delenv("TF_CPP_MIN_LOG_LEVEL")
    tetherjax_cli.quiet_xla(["sweep", "f.toml", "--verbose"])
    assert "TF_CPP_MIN_LOG_LEVEL" not in os.environ
    monkeypatch.setenv("TF_CPP_MIN_LOG_LEVEL", "0")  # the user's own choice stays
    tetherjax_cli.quiet_xla(["sweep"])
    assert os.environ["TF_CPP_MIN_LOG_LEVEL"] == "0"


def test_verbose_is_accepted_anywhere_and_removed_before_parsing(tmp_path):
    env = {**os.environ, "TETHERJAX_CACHE_DIR": "off"}
    r = subprocess.run(LAUNCH + ["point", "--ea-m", "20", "--verbose"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "UNSTABLE" in r.stdout
