"""Pure parsers of Slurm's machine-readable output: ``squeue``, ``sacct`` and ``sbatch
--parsable`` text in, task states (:class:`SlurmTaskState`) and job ids out, and
:func:`classify`, which maps a Slurm state to one of ``pending | running | done | failed |
cancelled | timeout``. Nothing here runs a command or reads a file.

Conventions: times in seconds; job ids are strings (``"123"``), array indices ints; a task
is identified by ``(job_id, array_index)`` (``array_index`` is ``None`` for a plain job).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from typing import Literal

log = logging.getLogger(__name__)

#: State name asdem uses for a task Slurm no longer knows (cancelled while pending in
#: Slurm 22.05 without accounting, or purged after ``MinJobAge``) and that left no result.
MISSING = "MISSING"

Category = Literal["pending", "running", "done", "failed", "cancelled", "timeout"]

_STATE_CATEGORY: dict[str, Category] = {
    "PENDING": "pending",
    "REQUEUED": "pending",
    "REQUEUE_HOLD": "pending",
    "REQUEUE_FED": "pending",
    "RESV_DEL_HOLD": "pending",
    "CONFIGURING": "running",
    "RUNNING": "running",
    "COMPLETING": "running",
    "SUSPENDED": "running",
    "STOPPED": "running",
    "RESIZING": "running",
    "SIGNALING": "running",
    "STAGE_OUT": "running",
    "COMPLETED": "done",
    "FAILED": "failed",
    "NODE_FAIL": "failed",
    "BOOT_FAIL": "failed",
    "OUT_OF_MEMORY": "failed",
    "SPECIAL_EXIT": "failed",
    "CANCELLED": "cancelled",
    "PREEMPTED": "cancelled",
    "REVOKED": "cancelled",
    MISSING: "cancelled",
    "TIMEOUT": "timeout",
    "DEADLINE": "timeout",
}
#: squeue's compact state codes (``%t``), in case a site's format uses them.
_SHORT_STATES = {
    "PD": "PENDING", "R": "RUNNING", "CF": "CONFIGURING", "CG": "COMPLETING",
    "CD": "COMPLETED", "F": "FAILED", "CA": "CANCELLED", "TO": "TIMEOUT",
    "NF": "NODE_FAIL", "OOM": "OUT_OF_MEMORY", "BF": "BOOT_FAIL", "DL": "DEADLINE",
    "PR": "PREEMPTED", "S": "SUSPENDED", "ST": "STOPPED", "RQ": "REQUEUED",
    "RH": "REQUEUE_HOLD", "RF": "REQUEUE_FED", "SE": "SPECIAL_EXIT", "RV": "REVOKED",
}
TERMINAL: frozenset[str] = frozenset({"done", "failed", "cancelled", "timeout"})


# --------------------------------------------------------------------------- states

@dataclass(frozen=True)
class SlurmTaskState:
    """The Slurm view of one array task (or plain job).

    ``state`` is the base state word (``"CANCELLED"`` for ``"CANCELLED by 0"``, which is kept
    in ``raw``); ``exit_code``/``signal`` from sacct's ``ExitCode`` (``None`` when the source,
    e.g. squeue, does not say); ``elapsed_s`` in seconds.
    """

    job_id: str
    array_index: int | None
    state: str
    raw: str = ""
    exit_code: int | None = None
    signal: int | None = None
    elapsed_s: float | None = None

    @property
    def category(self) -> Category:
        return classify(self.state)

    @property
    def terminal(self) -> bool:
        return self.category in TERMINAL

    @property
    def task_id(self) -> str:
        """``"123_4"`` (or ``"123"`` for a plain job), as Slurm prints it."""
        return self.job_id if self.array_index is None else f"{self.job_id}_{self.array_index}"


def classify(state: str) -> Category:
    """Map a Slurm job state to asdem's category.

    Accepts long names with or without trailers (``"CANCELLED by 0"``, ``"RUNNING+"``) and
    squeue's short codes. Unknown states count as ``failed`` (terminal): a state this code
    does not know must not keep a campaign polling forever.

    >>> classify("CANCELLED by 0"), classify("TIMEOUT"), classify("PD"), classify("COMPLETED")
    ('cancelled', 'timeout', 'pending', 'done')
    """
    word = _base_state(state)
    cat = _STATE_CATEGORY.get(word)
    if cat is None:
        log.warning("unknown Slurm state %r: counted as failed", state)
        return "failed"
    return cat


def _base_state(state: str) -> str:
    word = state.strip().split(" ", 1)[0].rstrip("+").upper()
    return _SHORT_STATES.get(word, word)


_JOBID = re.compile(r"^(\d+)(?:_(\d+|\[[^\]]*\]))?(?:\+\d+)?(?:\.\S+)?$")


def _expand_indices(spec: str) -> list[int]:
    """``"[1,3-5%2]"`` -> ``[1, 3, 4, 5]``; step syntax ``1-9:2`` is honoured."""
    body = spec.strip("[]").split("%", 1)[0]
    out: list[int] = []
    for part in body.split(","):
        part = part.strip()
        if not part:
            continue
        step = 1
        if ":" in part:
            part, s = part.split(":", 1)
            step = int(s)
        if "-" in part:
            a, b = part.split("-", 1)
            out.extend(range(int(a), int(b) + 1, step))
        else:
            out.append(int(part))
    return out


def _split_task_id(text: str) -> tuple[str, list[int | None]] | None:
    """``"123_4"`` -> ("123", [4]); ``"123_[5-7%2]"`` -> ("123", [5, 6, 7]);
    ``"123"`` -> ("123", [None]); job steps (``123_4.batch``) -> None."""
    text = text.strip()
    if "." in text:  # a job step line (sacct without -X): not a task of its own
        return None
    m = _JOBID.match(text)
    if not m:
        return None
    job, idx = m.group(1), m.group(2)
    if idx is None:
        return job, [None]
    if idx.startswith("["):
        return job, list(_expand_indices(idx))
    return job, [int(idx)]


def parse_elapsed(text: str) -> float | None:
    """sacct ``Elapsed`` / squeue ``%M`` -> seconds.

    >>> parse_elapsed("1-02:03:04"), parse_elapsed("0:04"), parse_elapsed("12:00:01.5")
    (93784.0, 4.0, 43201.5)
    """
    text = text.strip()
    if not text or text in ("INVALID", "UNLIMITED", "Unknown", "N/A"):
        return None
    days = 0
    if "-" in text:
        d, text = text.split("-", 1)
        days = int(d)
    parts = [float(p) for p in text.split(":")]
    secs = 0.0
    for p in parts:
        secs = secs * 60 + p
    return days * 86400 + secs


def _parse_exit(text: str) -> tuple[int | None, int | None]:
    """sacct ``ExitCode`` ``"3:0"`` -> (3, 0)."""
    text = text.strip()
    if ":" not in text:
        return (int(text), None) if text.isdigit() else (None, None)
    a, b = text.split(":", 1)
    return (int(a) if a.isdigit() else None, int(b) if b.isdigit() else None)


TaskKey = tuple[str, "int | None"]


def _task_rows(text: str):
    """(job id, array indices, columns) of each ``|``-separated line naming a job or task."""
    for line in text.splitlines():
        cols = line.strip().split("|")
        if len(cols) < 2:
            continue
        ids = _split_task_id(cols[0])
        if ids is not None:
            yield ids[0], ids[1], cols


def parse_sacct(text: str) -> dict[TaskKey, SlurmTaskState]:
    """Parse ``sacct -n -P -X -j IDS --format=JobID,State,ExitCode,Elapsed`` output.

    One line per job or array task, ``|``-separated; a pending array range
    (``123_[5-9%2]``) expands to one state per index; step lines (``123.batch``, without
    ``-X``) are skipped; a later line for the same task wins (requeued jobs). Works for
    the ``sacct -c`` (jobcomp) form too, which prints the same columns.
    """
    out: dict[TaskKey, SlurmTaskState] = {}
    for job, indices, cols in _task_rows(text):
        raw = cols[1].strip()
        code, sig = _parse_exit(cols[2]) if len(cols) > 2 else (None, None)
        elapsed = parse_elapsed(cols[3]) if len(cols) > 3 else None
        for idx in indices:
            out[(job, idx)] = SlurmTaskState(job, idx, _base_state(raw), raw, code, sig, elapsed)
    return out


def parse_squeue(text: str) -> dict[TaskKey, SlurmTaskState]:
    """Parse ``squeue -h [-r] [-t all] -j IDS -o '%i|%T|%M'`` output (``%M`` optional).

    Without ``-r`` pending tasks come as a range (``123_[3,5%2]``), expanded here.
    """
    out: dict[TaskKey, SlurmTaskState] = {}
    for job, indices, cols in _task_rows(text):
        raw = cols[1].strip()
        elapsed = parse_elapsed(cols[2]) if len(cols) > 2 else None
        for idx in indices:
            out[(job, idx)] = SlurmTaskState(job, idx, _base_state(raw), raw, None, None, elapsed)
    return out


def parse_sbatch(text: str) -> str:
    """``sbatch --parsable`` prints ``JOBID`` or ``JOBID;CLUSTER``: return the job id."""
    first = text.strip().splitlines()[0] if text.strip() else ""
    job = first.split(";", 1)[0].strip()
    if not job.isdigit():
        raise ValueError(f"sbatch printed no job id: {text!r}")
    return job
