"""A session-scoped local Slurm cluster for the ``@pytest.mark.slurm`` tests.

Usage in a test module::

    from slurm_fixture import slurm_cluster  # noqa: F401  (tests/ is on sys.path)

    @pytest.mark.slurm
    def test_x(slurm_cluster): ...

The fixture runs ``.ci/slurm.sh start`` (installs/starts munged, slurmctld, slurmd; one node,
partition ``debug``), points ``SLURM_CONF`` at its ``slurm.conf`` for the session, and runs
``.ci/slurm.sh stop`` at teardown, unless the cluster was already running before the session
(a developer's long-lived one) -- then it is left as it was.

Without root or without the Slurm binaries the tests are skipped, except under CI
(``CI=true``), where that is a failure: CI must run them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / ".ci" / "slurm.sh"


@dataclass(frozen=True)
class SlurmCluster:
    conf: Path
    start_seconds: float  # how long `.ci/slurm.sh start` took (0 if already running)


def _unavailable() -> str | None:
    if os.geteuid() != 0:
        return "the local Slurm cluster needs root"
    if not shutil.which("apt-get") and not shutil.which("slurmctld"):
        return "no slurmctld and no apt-get to install it"
    return None


def _running() -> bool:
    return subprocess.run([str(SCRIPT), "status"], capture_output=True).returncode == 0


@pytest.fixture(scope="session")
def slurm_cluster():
    why = _unavailable()
    if why:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI must run the Slurm tests: {why}")
        pytest.skip(why)
    env_line = subprocess.run([str(SCRIPT), "env"], capture_output=True, text=True,
                              check=True).stdout.strip()
    conf = Path(env_line.split("=", 1)[1])
    was_running = _running()
    t0 = time.monotonic()
    proc = subprocess.run([str(SCRIPT), "start"], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL)
    started = time.monotonic() - t0
    if proc.returncode != 0:
        pytest.fail(f".ci/slurm.sh start failed:\n{proc.stdout}\n{proc.stderr}")
    old = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = str(conf)
    try:
        yield SlurmCluster(conf, 0.0 if was_running else started)
    finally:
        if old is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = old
        if not was_running:
            subprocess.run([str(SCRIPT), "stop"], capture_output=True, stdin=subprocess.DEVNULL)
