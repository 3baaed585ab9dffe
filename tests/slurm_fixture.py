"""A session-scoped local Slurm cluster for the ``@pytest.mark.slurm`` tests.

Usage in a test module (``tests/conftest.py`` registers the fixture once for every module;
do not import it into a module, that would make a second session fixture)::

    @pytest.mark.slurm
    def test_x(slurm_cluster): ...

The fixture runs ``.ci/slurm.sh start`` (installs/starts munged, slurmctld, slurmd; one node,
partition ``debug``), points ``SLURM_CONF`` at its ``slurm.conf`` for the session, and runs
``.ci/slurm.sh stop`` at teardown when a test session started the cluster and no other
session uses it; a cluster a developer started (long-lived) is left as it was.

Without root or without the Slurm binaries the tests are skipped, except under CI
(``CI=true``), where that is a failure: CI must run them.

The cluster is one per machine (``/var/tmp/asdem-slurm``), so two test sessions at once
(two clean-clone CI runs, say) share it. Each session holds a shared ``flock`` on
``sessions.lock`` beside ``slurm.conf``; restarting or stopping the cluster needs the
exclusive lock, so no session pulls the cluster from under another's running job (that
killed a smoke case once: slurmctld purges a running batch job it finds after a restart,
and asdem reports the vanished task as cancelled). The last session out stops a cluster
that a test session started (``started-by-tests`` marker); a developer's own is left.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / ".ci" / "slurm.sh"


#: how long a restart waits for the other sessions to let go of the cluster
EXCLUSIVE_WAIT_S = 1800.0


class SessionLock:
    """A shared flock held while a session uses the cluster; exclusive to restart or stop it."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: IO[str] = path.open("a")

    def shared(self) -> None:
        fcntl.flock(self._file, fcntl.LOCK_SH)

    def try_exclusive(self) -> bool:
        """Exclusive now if no other session holds the lock; else False, and shared again
        (Linux drops the held lock before a conversion that then fails)."""
        try:
            fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            self.shared()
            return False

    @contextlib.contextmanager
    def exclusive(self, wait_s: float = EXCLUSIVE_WAIT_S, poll_s: float = 0.5) -> Iterator[None]:
        """Hold the lock alone (waiting up to ``wait_s`` for the others), then shared again.

        It waits holding nothing: two sessions that both want to restart would otherwise
        each keep the other's shared lock and wait for ever."""
        fcntl.flock(self._file, fcntl.LOCK_UN)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    self.shared()
                    raise TimeoutError(f"another test session kept the local Slurm cluster for "
                                       f"{wait_s:.0f} s (lock {self.path})") from None
                time.sleep(poll_s)
        try:
            yield
        finally:
            self.shared()

    def close(self) -> None:
        self._file.close()  # releases the lock


@dataclass(frozen=True)
class SlurmCluster:
    conf: Path
    start_seconds: float  # how long `.ci/slurm.sh start` took (0 if already running)
    lock: SessionLock = field(repr=False, compare=False)


def _unavailable() -> str | None:
    if os.geteuid() != 0:
        return "the local Slurm cluster needs root"
    if not shutil.which("apt-get") and not shutil.which("slurmctld"):
        return "no slurmctld and no apt-get to install it"
    return None


def _running() -> bool:
    return subprocess.run([str(SCRIPT), "status"], capture_output=True).returncode == 0


#: the fixture's instances alive in this process (pytest makes one per module that imports it)
_ACTIVE: list[Path] = []


@pytest.fixture(scope="session")
def slurm_cluster():
    if _ACTIVE:
        pytest.fail("slurm_cluster is set up twice in one session: a test module imports it; "
                    "tests/conftest.py registers it for every module")
    why = _unavailable()
    if why:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI must run the Slurm tests: {why}")
        pytest.skip(why)
    env_line = subprocess.run([str(SCRIPT), "env"], capture_output=True, text=True,
                              check=True).stdout.strip()
    conf = Path(env_line.split("=", 1)[1])
    lock = SessionLock(conf.parent / "sessions.lock")
    marker = conf.parent / "started-by-tests"
    lock.shared()  # waits while another session restarts the cluster
    t0 = time.monotonic()
    with (conf.parent / "start.lock").open("a") as start_lock:
        # two sessions starting at once would both find it down and both start it
        fcntl.flock(start_lock, fcntl.LOCK_EX)
        was_running = _running()
        if not was_running:
            marker.touch()
        proc = subprocess.run([str(SCRIPT), "start"], capture_output=True, text=True,
                              stdin=subprocess.DEVNULL)
    started = time.monotonic() - t0
    if proc.returncode != 0:
        lock.close()
        pytest.fail(f".ci/slurm.sh start failed:\n{proc.stdout}\n{proc.stderr}")
    old = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = str(conf)
    _ACTIVE.append(conf)
    try:
        yield SlurmCluster(conf, 0.0 if was_running else started, lock)
    finally:
        _ACTIVE.remove(conf)
        if old is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = old
        # the last session out stops a cluster that tests started; others leave it running
        if marker.exists() and lock.try_exclusive():
            subprocess.run([str(SCRIPT), "stop"], capture_output=True, stdin=subprocess.DEVNULL)
            marker.unlink(missing_ok=True)
        lock.close()
