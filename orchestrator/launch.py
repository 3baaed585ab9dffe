"""Running one rendered case directory with LIGGGHTS: the only module that starts it.

A case runs its decks in order (``case.json`` ``stages``: packing, then the reference and
the excited wave runs), each as ``[mpirun -np N] liggghts -in DECK -log LOG`` with
``cwd`` = the case directory, never through a shell. Screen output goes to a file
(``-screen none`` makes LIGGGHTS 3.8 crash while reading meshes). The outcome is
``run.json`` in the case directory, written atomically.

Commands are read at call time from ``ASDEM_LIGGGHTS`` (default ``liggghts``) and
``ASDEM_MPIRUN`` (default ``mpirun``); both may hold several words (e.g. a wrapper).

Also a module command, used by the Slurm array script:
``python -m orchestrator.launch CASE_DIR [--timeout S] [--np N] [--mpi-launcher mpirun|srun|none]``.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from orchestrator.casedir import read_case_json, write_json_atomic
from orchestrator.models import RunRecord, StageResult

RUN_JSON = "run.json"
#: process group of a running stage, so a later run can kill an orphan of a killed asdem
PID_FILE = ".running.pid"
_running_groups: set[int] = set()
_running_lock = threading.Lock()
_ASDEM_LINE = re.compile(r"^ASDEM (\w+) (.*)$")
_ERROR_LINE = re.compile(r"^ERROR( on proc \d+)?:")


def liggghts_command() -> list[str]:
    return shlex.split(os.environ.get("ASDEM_LIGGGHTS", "liggghts"))


def mpirun_command() -> list[str]:
    return shlex.split(os.environ.get("ASDEM_MPIRUN", "mpirun"))


def build_argv(deck: str, log: str, np: int = 1, mpi_launcher: str = "mpirun") -> list[str]:
    """The argv of one LIGGGHTS run (a list, for subprocess without a shell).

    >>> build_argv("in.packing", "log.packing")
    ['liggghts', '-in', 'in.packing', '-log', 'log.packing']
    """
    argv: list[str] = []
    if np > 1 or mpi_launcher == "srun":
        if mpi_launcher == "srun":
            argv += shlex.split(os.environ.get("ASDEM_SRUN", "srun")) + ["-n", str(np)]
        elif mpi_launcher == "mpirun":
            argv += mpirun_command() + ["-np", str(np)]
    return argv + liggghts_command() + ["-in", deck, "-log", log]


def run_environment() -> dict[str, str]:
    env = dict(os.environ)
    # Open MPI refuses to start as root without these (containers and CI run as root)
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    # one MPI rank is one core: no hidden threading on top
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


# --- pure log parsing ------------------------------------------------------------------


def first_error_line(text: str) -> str | None:
    """The first ``ERROR:`` line LIGGGHTS (or an asdem deck check) printed."""
    for line in text.splitlines():
        if _ERROR_LINE.match(line):
            return line.strip()
    return None


def asdem_reports(text: str) -> dict[str, dict[str, float]]:
    """``ASDEM <what> key=value ...`` lines printed by the decks -> {what: {key: value}}.

    >>> asdem_reports("ASDEM fill atoms=10 top=0.02\\nprint ...\\n")
    {'fill': {'atoms': 10.0, 'top': 0.02}}
    """
    out: dict[str, dict[str, float]] = {}
    for line in text.splitlines():
        m = _ASDEM_LINE.match(line)
        if not m:
            continue
        fields = dict(item.partition("=")[::2] for item in m.group(2).split())
        # wave lines carry run=reference|excited: keep the two apart
        name = f"{m.group(1)}_{fields.pop('run')}" if "run" in fields else m.group(1)
        values = {}
        for key, raw in fields.items():
            try:
                values[key] = float(raw)
            except ValueError:
                pass
        out[name] = values
    return out


def packing_report(reports: dict[str, dict[str, float]]) -> dict[str, float]:
    """The numbers a user needs with every result: atoms, soil height, compression ratio
    reached, plate force (N) and stress (Pa) after compression."""
    c = reports.get("compressed", {})
    keys = {"atoms": "atoms", "soil_height": "soil_height", "ratio": "compression_ratio",
            "plate_force": "plate_force", "plate_stress": "plate_stress"}
    return {new: c[old] for old, new in keys.items() if old in c}


def lost_particles(reports: dict[str, dict[str, float]]) -> str | None:
    """A reason if atoms went missing between the fill and the end of the wave runs."""
    counts = [(name, r["atoms"]) for name, r in reports.items() if "atoms" in r]
    if not counts:
        return None
    first = counts[0][1]
    for name, n in counts[1:]:
        if n < first:
            return f"lost particles: {int(first - n)} of {int(first)} left the box by '{name}'"
    return None


def log_tail(text: str, lines: int = 15) -> str:
    return "\n".join(text.splitlines()[-lines:])


# --- running ---------------------------------------------------------------------------


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except FileNotFoundError:
        return ""


def _die_with_parent() -> None:
    """In the child: get SIGKILL when asdem dies (Linux), so a killed campaign leaves no
    LIGGGHTS writing into a case directory that a resumed campaign reruns."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def kill_running() -> None:
    """Kill every LIGGGHTS process group this process started (on Ctrl-C)."""
    with _running_lock:
        groups = list(_running_groups)
    for pgid in groups:
        try:
            os.killpg(pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def kill_orphan(case_dir: Path) -> None:
    """A stage left running by a killed asdem (pid file still there): kill its group."""
    path = case_dir / PID_FILE
    try:
        pgid = int(path.read_text().strip())
    except (FileNotFoundError, ValueError):
        return
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    path.unlink(missing_ok=True)


def run_stage(case_dir: Path, deck: str, timeout: float, np: int, mpi_launcher: str) -> tuple[StageResult, str]:
    """Run one deck; returns the result and the log text (log + screen)."""
    name = deck.removeprefix("in.")
    log, screen = f"log.{name}", f"screen.{name}"
    argv = build_argv(deck, log, np, mpi_launcher)
    start = time.monotonic()
    timed_out = False
    try:
        with open(case_dir / screen, "wb") as out:
            # own session, so a timeout can kill mpirun and all its ranks together
            proc = subprocess.Popen(argv, cwd=case_dir, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=run_environment(), start_new_session=True,
                                    preexec_fn=_die_with_parent)
            (case_dir / PID_FILE).write_text(str(proc.pid))
            with _running_lock:
                _running_groups.add(proc.pid)
            try:
                returncode = proc.wait(timeout=max(timeout, 0.001))
            except subprocess.TimeoutExpired:
                timed_out = True
                os.killpg(proc.pid, signal.SIGKILL)
                returncode = proc.wait()
            except BaseException:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                raise
            finally:
                with _running_lock:
                    _running_groups.discard(proc.pid)
                (case_dir / PID_FILE).unlink(missing_ok=True)
    except FileNotFoundError as exc:
        return StageResult(deck, argv, None, 0.0, f"cannot start {argv[0]!r}: {exc.strerror}"), ""
    wall = time.monotonic() - start
    text = _read(case_dir / log) + "\n" + _read(case_dir / screen)
    return StageResult(deck, argv, returncode, wall, first_error_line(text), timed_out), text


def run_case(case_dir: Path, timeout: float | None = None, np: int | None = None,
             mpi_launcher: str = "mpirun") -> RunRecord:
    """Run every stage of a rendered case; write and return its RunRecord.

    Stops at the first failing stage. ``timeout`` (s) bounds the whole case; by default
    the case's own ``execution`` settings apply.
    """
    case_dir = Path(case_dir).resolve()
    meta = read_case_json(case_dir)
    execution = meta.get("execution", {})
    timeout = float(timeout if timeout is not None else execution.get("timeout", 3600.0))
    np = int(np if np is not None else execution.get("np", 1))
    kill_orphan(case_dir)
    (case_dir / RUN_JSON).unlink(missing_ok=True)
    stages: list[StageResult] = []
    logs: list[str] = []
    start = time.monotonic()
    status, reason = "ok", "finished"
    for deck in meta["stages"]:
        remaining = timeout - (time.monotonic() - start)
        result, text = run_stage(case_dir, deck, remaining, np, mpi_launcher)
        stages.append(result)
        logs.append(text)
        if result.returncode is None:
            status, reason = "missing-binary", result.error_line or "cannot start liggghts"
        elif result.timed_out:
            status, reason = "timeout", f"{deck} exceeded the case timeout of {timeout:g} s"
        elif result.returncode != 0:
            status, reason = "failed", f"{deck} exited with code {result.returncode}" + (
                f": {result.error_line}" if result.error_line else "")
        elif result.error_line:
            status, reason = "failed", f"{deck} printed {result.error_line!r}"
        if status != "ok":
            break
    all_logs = "\n".join(logs)
    reports = asdem_reports(all_logs)
    if status == "ok":
        lost = lost_particles(reports)
        if lost:
            status, reason = "lost-particles", lost
    last = stages[-1] if stages else None
    record = RunRecord(
        case_id=meta["case_id"], status=status, reason=reason, wall_time=time.monotonic() - start,
        returncode=last.returncode if last else None,
        error_line=next((s.error_line for s in stages if s.error_line), None),
        log_tail=log_tail(logs[-1] if logs else ""), stages=stages, packing=packing_report(reports))
    write_json_atomic(case_dir / RUN_JSON, record.to_json())
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m orchestrator.launch",
                                     description="Run one rendered asdem case directory with LIGGGHTS.")
    parser.add_argument("case_dir", type=Path)
    parser.add_argument("--timeout", type=float, default=None, help="seconds for the whole case")
    parser.add_argument("--np", type=int, default=None, help="MPI ranks")
    parser.add_argument("--mpi-launcher", choices=["mpirun", "srun", "none"], default="mpirun")
    args = parser.parse_args(argv)
    record = run_case(args.case_dir, args.timeout, args.np, args.mpi_launcher)
    print(f"{record.case_id}: {record.status} ({record.reason}) in {record.wall_time:.1f} s")
    return 0 if record.ok else 1


if __name__ == "__main__":
    sys.exit(main())
