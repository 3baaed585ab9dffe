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
import contextlib
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from orchestrator import casedir
from orchestrator.errors import OutputError
from orchestrator.indices import IndexSettings, compute_indices
from orchestrator.models import RunRecord, StageResult
from orchestrator.signals import parse_record, receiver_signal

#: process group of a running stage, so a later run can kill an orphan of a killed asdem
PID_FILE = ".running.pid"
#: the return code of a stage not started because asdem was interrupted (as by SIGINT)
INTERRUPTED_RC = -int(signal.SIGINT)
_running_groups: set[int] = set()
_running_lock = threading.Lock()
#: set on Ctrl-C (kill_running): no stage starts after it, so a case waiting for cores, on
#: its next stage or on a retry cannot start LIGGGHTS while asdem is on its way out
_stopping = threading.Event()
_ASDEM_LINE = re.compile(r"^ASDEM (\w+) (.*)$")
_ERROR_LINE = re.compile(r"^ERROR( on proc \d+)?:")


def liggghts_command() -> list[str]:
    return shlex.split(os.environ.get("ASDEM_LIGGGHTS", "liggghts"))


def mpirun_command() -> list[str]:
    return shlex.split(os.environ.get("ASDEM_MPIRUN", "mpirun"))


def build_argv(deck: str, log: str, ranks: int = 1, mpi_launcher: str = "mpirun") -> list[str]:
    """The argv of one LIGGGHTS run (a list, for subprocess without a shell).

    >>> build_argv("in.packing", "log.packing")
    ['liggghts', '-in', 'in.packing', '-log', 'log.packing']
    """
    argv: list[str] = []
    if ranks > 1 or mpi_launcher == "srun":
        if mpi_launcher == "srun":
            argv += shlex.split(os.environ.get("ASDEM_SRUN", "srun")) + ["-n", str(ranks)]
        elif mpi_launcher == "mpirun":
            argv += mpirun_command() + ["-np", str(ranks)]
    return argv + liggghts_command() + ["-in", deck, "-log", log]


def liggghts_version() -> str | None:
    """The version line LIGGGHTS prints (part of a case's run key; recorded with the
    campaign for the report); None when LIGGGHTS cannot be started."""
    try:
        # -log none: without it LIGGGHTS writes log.liggghts into the current directory
        out = subprocess.run([*liggghts_command(), "-log", "none", "-h"], capture_output=True, text=True, timeout=30,
                             stdin=subprocess.DEVNULL, env=run_environment())
    except (OSError, subprocess.TimeoutExpired):
        return None
    return next((line.strip() for line in out.stdout.splitlines() if "LIGGGHTS" in line and "Version" in line), None)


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
    # a case on a shared packing reports its own plate force after relaxing
    c = {**reports.get("compressed", {}), **reports.get("relaxed", {})}
    keys = {"atoms": "atoms", "soil_height": "soil_height", "ratio": "compression_ratio",
            "plate_force": "plate_force", "plate_stress": "plate_stress"}
    out = {new: c[old] for old, new in keys.items() if old in c}
    # stress control: the stress at the end of the stroke (the controlled one, before the hold)
    if "plate_stress" in reports.get("stroke", {}):
        out["stroke_plate_stress"] = reports["stroke"]["plate_stress"]
    # a fill ended on a settled soil: when (steps from the start of the fill)
    if "steps" in reports.get("fill", {}):
        out["fill_steps"] = reports["fill"]["steps"]
    # seating: where the plate went on at the plate speed
    for key in ("plate_stress", "ratio"):
        if key in reports.get("seated", {}):
            out[f"seated_{key}"] = reports["seated"][key]
    return out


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
    """Kill every LIGGGHTS process group this process started, and start no more (on
    Ctrl-C) until ``allow_starts``."""
    with _running_lock:
        _stopping.set()
        groups = list(_running_groups)
    for pgid in groups:
        try:
            os.killpg(pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def allow_starts() -> None:
    """Let stages start again (a pool starting work after an earlier one was stopped)."""
    _stopping.clear()


def stopping() -> bool:
    """Whether kill_running was called since the last allow_starts."""
    return _stopping.is_set()


def kill_orphan(case_dir: Path, path: Path) -> None:
    """A stage left running by a killed asdem (pid file still there): kill its group."""
    try:
        pgid = int(path.read_text().strip())
    except (FileNotFoundError, ValueError):
        return
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    path.unlink(missing_ok=True)


@dataclass
class _Started:
    """A LIGGGHTS process of one stage, running."""

    deck: str
    argv: list[str]
    proc: subprocess.Popen
    start: float
    log: str
    screen: str
    pid_file: Path


def _start(case_dir: Path, deck: str, ranks: int, mpi_launcher: str) -> _Started | StageResult:
    """Start one deck (a StageResult instead if the command cannot start)."""
    name = deck.removeprefix("in.")
    log, screen = f"log.{name}", f"screen.{name}"
    argv = build_argv(deck, log, ranks, mpi_launcher)
    # started and registered under the lock kill_running takes: a stage either starts
    # before it (and is killed) or sees it and does not start
    with _running_lock:
        if _stopping.is_set():
            return StageResult(deck, argv, INTERRUPTED_RC, 0.0, "not started: asdem was interrupted")
        try:
            with open(case_dir / screen, "wb") as out:
                # own session, so a timeout can kill mpirun and all its ranks together
                proc = subprocess.Popen(argv, cwd=case_dir, stdout=out, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, env=run_environment(), start_new_session=True,
                                        preexec_fn=_die_with_parent)
        except FileNotFoundError as exc:
            return StageResult(deck, argv, None, 0.0, f"cannot start {argv[0]!r}: {exc.strerror}")
        _running_groups.add(proc.pid)
    pid_file = case_dir / f"{PID_FILE}.{name}"
    pid_file.write_text(str(proc.pid))
    return _Started(deck, argv, proc, time.monotonic(), log, screen, pid_file)


def _kill(started: _Started) -> None:
    try:
        os.killpg(started.proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    started.proc.wait()


def _finish(case_dir: Path, started: _Started, timed_out: bool = False, stopped: bool = False) -> tuple[StageResult, str]:
    """The result of a stage whose process has ended (or was just killed)."""
    returncode = started.proc.wait()
    with _running_lock:
        _running_groups.discard(started.proc.pid)
    started.pid_file.unlink(missing_ok=True)
    text = _read(case_dir / started.log) + "\n" + _read(case_dir / started.screen)
    # a run stopped early on purpose was killed by us: that is not its failure
    rc = 0 if stopped else returncode
    return StageResult(started.deck, started.argv, rc, time.monotonic() - started.start,
                       first_error_line(text), timed_out), text


def run_stage(case_dir: Path, deck: str, timeout: float, ranks: int, mpi_launcher: str) -> tuple[StageResult, str]:
    """Run one deck; returns the result and the log text (log + screen)."""
    started = _start(case_dir, deck, ranks, mpi_launcher)
    if isinstance(started, StageResult):
        return started, ""
    timed_out = False
    try:
        started.proc.wait(timeout=max(timeout, 0.001))
    except subprocess.TimeoutExpired:
        timed_out = True
        _kill(started)
    except BaseException:
        _kill(started)
        raise
    return _finish(case_dir, started, timed_out)


def _common_records(case_dir: Path) -> list[list[str]]:
    """Complete lines of the reference and the excited record, as written so far."""
    return [casedir.read_record_lines(case_dir, run) for run in ("reference", "excited")]


def judge_prefixes(ref: list[str], exc: list[str], judged: int, chunk: int,
                   stop_rule: Callable[[str, str], float | None]) -> tuple[tuple[int, float] | None, int]:
    """Ask ``stop_rule`` about the record prefixes of ``judged + chunk``, ``judged + 2 chunk``,
    ... lines that both records have complete. Returns ((lines, stop time) of the first it
    accepts, or None) and the lines judged so far. Judging fixed prefixes, not whatever was
    written when asdem looked, makes where a run stops (and so its indices) the same
    however fast the two runs went."""
    n = min(len(ref), len(exc))
    while judged + chunk <= n:
        judged += chunk
        stop_at = stop_rule("".join(ref[:judged]), "".join(exc[:judged]))
        if stop_at is not None:
            return (judged, stop_at), judged
    return None, judged


def run_wave_pair(case_dir: Path, decks: list[str], timeout: float, ranks: int,
                  mpi_launcher: str, stop_rule: Callable[[str, str], float | None] | None,
                  poll_s: float = 0.5, chunk: int = 50) -> tuple[list[StageResult], list[str], float | None]:
    """Run the reference and the excited wave decks side by side. With ``stop_rule``
    (called on prefixes of ``chunk`` lines more at a time; returns the time to stop at,
    or None), both are stopped once the first wave is received and gated, and both
    records are cut to that prefix. Returns the stage results, log texts and the stop time."""
    started = [_start(case_dir, d, ranks, mpi_launcher) for d in decks]
    if any(isinstance(s, StageResult) for s in started):
        for s in started:
            if isinstance(s, _Started):
                _kill(s)
        return [s if isinstance(s, StageResult) else _finish(case_dir, s)[0] for s in started], ["", ""], None
    deadline = time.monotonic() + timeout
    stop: tuple[int, float] | None = None
    judged = 0
    timed_out = False
    try:
        while any(s.proc.poll() is None for s in started):
            if time.monotonic() > deadline:
                timed_out = True
                break
            time.sleep(poll_s)
            if stop_rule is None or any(s.proc.poll() not in (None, 0) for s in started):
                continue
            stop, judged = judge_prefixes(*_common_records(case_dir), judged, chunk, stop_rule)
            if stop is not None:
                break
    finally:
        for s in started:
            if s.proc.poll() is None:
                _kill(s)
    if stop is not None:
        ref, exc = _common_records(case_dir)
        casedir.cut_records(case_dir, {"reference": ref[:stop[0]], "excited": exc[:stop[0]]})
    stop_at = stop[1] if stop is not None else None
    results = [_finish(case_dir, s, timed_out=timed_out, stopped=stop_at is not None) for s in started]
    return [r for r, _ in results], [t for _, t in results], stop_at


def stage_outcome(result: StageResult, timeout: float) -> tuple[str, str]:
    """(status, reason) of one finished stage."""
    deck = result.deck
    if result.returncode is None:
        return "missing-binary", result.error_line or "cannot start liggghts"
    if result.timed_out:
        return "timeout", f"{deck} exceeded the case timeout of {timeout:g} s"
    if result.returncode != 0:
        return "failed", f"{deck} exited with code {result.returncode}" + (
            f": {result.error_line}" if result.error_line else "")
    if result.error_line:
        return "failed", f"{deck} printed {result.error_line!r}"
    return "ok", "finished"


#: A first wave weaker than this fraction of the drive (the exciter force difference) is
#: not the wave: DEM carries an exponentially small precursor (one contact per step, here
#: 1e-12 N against a 1e-3 N wave) long before the wave itself arrives.
EARLY_STOP_MIN_AMPLITUDE = 1e-6


def early_stop_rule(meta: dict[str, Any], margin: float) -> Callable[[str, str], float | None]:
    """Stop once the first-wave gate is complete and the records reach ``margin`` gate
    lengths past its end (computed by the real indices code on the records so far), the
    first wave being at least EARLY_STOP_MIN_AMPLITUDE of the drive."""
    wave = meta["wave"]
    settings = IndexSettings.from_mapping(meta.get("indices") or {})

    def rule(reference_text: str, excited_text: str) -> float | None:
        try:
            excited, reference = parse_record(excited_text, "excited"), parse_record(reference_text, "reference")
            sig = receiver_signal(excited, reference, dt=wave["dt"])
        except OutputError:
            return None
        if sig.time[-1] <= 0:
            return None
        ind = compute_indices(sig, wave["path_length"], wave["frequency"], settings)
        gate = ind.gate
        if gate is None or not gate.complete or "no_arrival" in ind.flags:
            return None
        drive = float(np.max(np.abs(np.asarray(excited.exciter_fy) - np.asarray(reference.exciter_fy))))
        if not abs(ind.first_peak_amplitude) >= EARLY_STOP_MIN_AMPLITUDE * drive:
            return None
        stop = gate.end + margin * (gate.end - gate.start)
        return float(sig.time[-1]) if sig.time[-1] >= stop else None

    return rule


class CoreSlots:
    """Cores shared by the cases of a pool: a stage holds as many as it runs processes, so
    the cores stay busy (two packings at once) without oversubscribing MPI ranks. Acquired
    all at once, so two cases never deadlock holding one each."""

    def __init__(self, cores: int) -> None:
        self.cores, self.free = cores, cores
        self._cond = threading.Condition()

    @contextlib.contextmanager
    def hold(self, n: int, at_least: int | None = None):
        """Hold ``n`` cores, or as soon as ``at_least`` are free, as many as are free
        (then up to ``n``)."""
        n = min(n, self.cores)
        at_least = n if at_least is None else min(at_least, n)
        with self._cond:
            self._cond.wait_for(lambda: self.free >= at_least)
            held = min(n, self.free)
            self.free -= held
        try:
            yield held
        finally:
            with self._cond:
                self.free += held
                self._cond.notify_all()


def stage_cores(step: str | list[str], ranks: int) -> tuple[int, int]:
    """(cores wanted, cores enough to start) of a stage. A wave pair is two processes; on
    one rank each it starts on one free core rather than leave that core idle until a
    second frees (the pair's short runs then share it with the other case's stage). MPI
    ranks are never oversubscribed: they busy-wait."""
    if not isinstance(step, list):
        return ranks, ranks
    return 2 * ranks, (1 if ranks == 1 else 2 * ranks)


def run_case(case_dir: Path, timeout: float | None = None, ranks: int | None = None,
             mpi_launcher: str = "mpirun", slots: CoreSlots | None = None) -> RunRecord:
    """Run every stage of a rendered case; write and return its RunRecord.

    Stops at the first failing stage. ``timeout`` (s) bounds the whole case; by default
    the case's own ``execution`` settings apply. With early stop on (case.json
    ``early_stop``), the two wave runs go side by side and end once the first wave is
    gated. A case started from a shared packing finds that packing's report in
    ``packing_report.json`` (soil height, compression ratio reached).
    """
    case_dir = Path(case_dir).resolve()
    meta = casedir.read_case_json(case_dir)
    execution = meta.get("execution", {})
    timeout = float(timeout if timeout is not None else execution.get("timeout", 3600.0))
    ranks = int(ranks if ranks is not None else execution.get("np", 1))
    for stale in case_dir.glob(f"{PID_FILE}*"):
        kill_orphan(case_dir, stale)
    casedir.clear_run_record(case_dir)
    stages: list[StageResult] = []
    logs: list[str] = []
    start = time.monotonic()
    status, reason = "ok", "finished"
    early = meta.get("early_stop")
    plan: list[str | list[str]] = list(meta["stages"])
    if early:
        plan = [*plan[:-2], plan[-2:]]
    stop_at = None
    for step in plan:
        # a pool lends its cores stage by stage (stage_cores)
        asked = time.monotonic()
        with (slots.hold(*stage_cores(step, ranks)) if slots else contextlib.nullcontext()):
            start += time.monotonic() - asked  # waiting for cores is not the case's time
            remaining = timeout - (time.monotonic() - start)
            if isinstance(step, list):
                # the rule is asked once per drive period of samples
                chunk = max(1, round(1.0 / (meta["wave"]["frequency"] * meta["wave"]["sample_interval"])))
                results, texts, stop_at = run_wave_pair(case_dir, step, remaining, ranks, mpi_launcher,
                                                        early_stop_rule(meta, float(early["margin"])), chunk=chunk)
            else:
                result, text = run_stage(case_dir, step, remaining, ranks, mpi_launcher)
                results, texts = [result], [text]
        stages += results
        logs += texts
        for result in results:
            status, reason = stage_outcome(result, timeout)
            if status != "ok":
                break
        if status != "ok":
            break
    all_logs = "\n".join(logs)
    reports = asdem_reports(all_logs)
    if status == "ok":
        lost = lost_particles(reports)
        if lost:
            status, reason = "lost-particles", lost
        elif stop_at is not None:
            reason = f"finished (early stop at t = {stop_at * 1e6:.1f} us)"
    packing = casedir.read_packing_report(case_dir)
    packing.update(packing_report(reports))
    last = stages[-1] if stages else None
    record = RunRecord(
        case_id=meta["case_id"], status=status, reason=reason, wall_time=time.monotonic() - start,
        returncode=last.returncode if last else None,
        error_line=next((s.error_line for s in stages if s.error_line), None),
        log_tail=log_tail(logs[-1] if logs else ""), stages=stages, packing=packing)
    casedir.write_run_record(case_dir, record)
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
