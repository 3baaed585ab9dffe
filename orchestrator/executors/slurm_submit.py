"""The Slurm job array: its script (rendered, pure) and its submission (``sbatch``).

- :func:`render_array_script` (pure) renders ``templates/slurm/array.sbatch.j2``: task ``i``
  of the array runs the case on line ``i + 1`` of a sidecar ``cases.txt``.
- :func:`submit_array` writes ``cases.txt`` + ``array.sbatch`` into a fresh batch directory
  ``<workdir>/slurm/batch-NNNN/``, calls ``sbatch --parsable`` (argv list, never a shell) and
  returns a :class:`Submission` (job id + task index -> case dir). It also writes
  ``submission.json`` into the batch directory, so :func:`load_submissions` can find the
  jobs again from another process even without the campaign store.
- :func:`cancel` (``scancel``) and :func:`run_command`, the one way a Slurm command is run
  (a missing command is a :class:`~orchestrator.errors.ConfigError` naming the setting).
"""

from __future__ import annotations

import json
import logging
import os
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchestrator import templating
from orchestrator.casedir import write_atomic
from orchestrator.errors import AsdemError, ConfigError
from orchestrator.executors.slurm_parsers import parse_sbatch
from orchestrator.slurm_settings import SlurmSettings, time_limit_seconds

log = logging.getLogger(__name__)

TEMPLATE_NAME = "slurm/array.sbatch.j2"
#: Placeholder in a task command that the script replaces by the (quoted) case directory.
CASE_DIR_TOKEN = "{case_dir}"


def _template_dirs(user_dir: str | Path | None) -> list[str]:
    """User directory, ``$ASDEM_TEMPLATES`` (read now), then the packaged templates."""
    dirs: list[str] = []
    if user_dir:
        dirs.append(str(Path(user_dir).expanduser()))
    env_dir = os.environ.get("ASDEM_TEMPLATES")
    if env_dir:
        dirs.append(str(Path(env_dir).expanduser()))
    dirs.append(str(packaged_template_dir()))
    return dirs


def packaged_template_dir() -> Path:
    """The packaged templates (the deck templates' directory, found the same way)."""
    return templating.packaged_template_dir()


def array_spec(n_tasks: int, max_concurrent: int | None) -> str:
    """``--array`` value for ``n_tasks`` tasks.

    >>> array_spec(3, None), array_spec(10, 4), array_spec(1, 4)
    ('0-2', '0-9%4', '0-0%4')
    """
    if n_tasks < 1:
        raise ValueError("an array needs at least one task")
    spec = f"0-{n_tasks - 1}"
    return spec if max_concurrent is None else f"{spec}%{max_concurrent}"


def task_command_text(task_command: Sequence[str]) -> str:
    """Shell-quote an argv; the token ``{case_dir}`` becomes ``"$CASE_DIR"``.

    >>> task_command_text(["python", "-m", "orchestrator.launch", "{case_dir}", "--np", "2"])
    'python -m orchestrator.launch "$CASE_DIR" --np 2'
    """
    if isinstance(task_command, str) or not task_command:
        raise ConfigError(f"task command must be a non-empty argv list, got {task_command!r}")
    words = []
    for arg in task_command:
        if not isinstance(arg, str) or "\n" in arg or "\r" in arg or "\0" in arg:
            raise ConfigError(f"task command argument {arg!r}: must be a one-line string")
        words.append('"$CASE_DIR"' if arg == CASE_DIR_TOKEN else shlex.quote(arg))
    return " ".join(words)


def render_array_script(
    case_dirs: Sequence[Path | str],
    settings: SlurmSettings,
    task_command: Sequence[str],
    workdir: Path | str,
) -> str:
    """The sbatch script for one array over ``case_dirs`` (pure: nothing is written).

    ``workdir`` is the batch directory the script will live in: the script reads
    ``<workdir>/cases.txt`` (one absolute case directory per line, task ``i`` = line
    ``i + 1``, see :func:`cases_file_text`) and logs to ``<workdir>/logs/%A_%a.out``.
    ``task_command`` is an argv list run in the case directory; ``{case_dir}`` in it is
    replaced by the case directory.
    """
    if not case_dirs:
        raise ValueError("render_array_script: no case directories")
    workdir = Path(workdir)
    env = templating.environment(_template_dirs(settings.template_dir))
    ctx = {
        "job_name": settings.job_name,
        "partition": settings.partition,
        "account": settings.account,
        "time_limit": settings.time_limit,
        "nodes": settings.nodes,
        "ntasks": settings.ranks_per_case,
        "cpus_per_task": settings.cpus_per_task,
        "array_spec": array_spec(len(case_dirs), settings.max_concurrent),
        "output": str(workdir / "logs" / "%A_%a.out"),
        "extra_sbatch": list(settings.extra_sbatch),
        "setup": list(settings.setup),
        "cases_file": shlex.quote(str(workdir / "cases.txt")),
        "n_cases": len(case_dirs),
        "task_command": task_command_text(task_command),
    }
    if any(c in ctx["output"] for c in " \t\n"):
        # #SBATCH lines cannot quote: a blank in the path would cut the option.
        raise ConfigError(f"Slurm work directory {str(workdir)!r}: must not contain blanks")
    return templating.render_template(env, TEMPLATE_NAME, ctx, "Slurm template")


def cases_file_text(case_dirs: Sequence[Path | str]) -> str:
    """Content of ``cases.txt``: absolute case directories, one per line."""
    lines = []
    for d in case_dirs:
        s = str(Path(d).resolve())
        if "\n" in s or "\r" in s:
            raise ConfigError(f"case directory {s!r}: newline in path")
        lines.append(s)
    return "\n".join(lines) + "\n"


def launch_command(
    settings: SlurmSettings,
    *,
    python: str | None = None,
    timeout_s: float | None = None,
) -> list[str]:
    """The default per-task argv: ``python -m orchestrator.launch {case_dir} --np N ...``.

    ``python`` defaults to this interpreter (read now), which must exist on the compute
    nodes (shared file system / same environment). ``timeout_s`` defaults to the Slurm time
    limit minus a minute (at least 90 %), so launch records ``timeout`` in ``run.json``
    before Slurm kills the task.
    """
    if timeout_s is None:
        limit = time_limit_seconds(settings.time_limit)
        timeout_s = max(limit - 60, int(limit * 0.9))
    launcher = settings.mpi_launcher if settings.ranks_per_case > 1 else "none"
    return [python or sys.executable, "-m", "orchestrator.launch", CASE_DIR_TOKEN,
            "--timeout", str(timeout_s), "--np", str(settings.ranks_per_case),
            "--mpi-launcher", launcher]


# --------------------------------------------------------------------------- submission

@dataclass(frozen=True, eq=True)
class Submission:
    """One submitted array: ``task_map`` maps the array index to the case directory.

    ``submitted_at`` is Unix time (s); ``batch_dir`` holds the script, cases.txt and logs.
    The campaign store can keep it as rows ``(job_id, array_index, case_id, submitted_at)``
    and rebuild it with ``Submission(job_id, {index: case_dir, ...}, submitted_at)``.
    """

    job_id: str
    task_map: Mapping[int, Path]
    submitted_at: float = 0.0
    batch_dir: Path | None = None

    def to_json(self) -> dict[str, Any]:
        return {"job_id": self.job_id, "submitted_at": self.submitted_at,
                "batch_dir": str(self.batch_dir) if self.batch_dir else None,
                "tasks": {str(i): str(p) for i, p in sorted(self.task_map.items())}}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Submission:
        return cls(str(data["job_id"]),
                   {int(i): Path(p) for i, p in data["tasks"].items()},
                   float(data.get("submitted_at", 0.0)),
                   Path(data["batch_dir"]) if data.get("batch_dir") else None)

    def log_file(self, index: int) -> Path | None:
        """The task's stdout/stderr file (may not exist yet)."""
        return self.batch_dir / "logs" / f"{self.job_id}_{index}.out" if self.batch_dir else None


def run_command(argv: list[str], what: str) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(argv, capture_output=True, text=True, check=False, timeout=120)
    except FileNotFoundError as e:
        raise ConfigError(f"slurm.{what} = {argv[0]!r}: command not found") from e


def _new_batch_dir(workdir: Path) -> Path:
    root = workdir / "slurm"
    root.mkdir(parents=True, exist_ok=True)
    n = 1 + max((int(p.name.split("-")[1]) for p in root.glob("batch-*")
                 if p.name.split("-")[1].isdigit()), default=0)
    while True:
        d = root / f"batch-{n:04d}"
        try:
            d.mkdir()  # atomic: two processes never get the same batch directory
            return d
        except FileExistsError:
            n += 1


def submit_array(
    case_dirs: Sequence[Path | str],
    settings: SlurmSettings,
    workdir: Path | str,
    task_command: Sequence[str] | None = None,
) -> Submission:
    """Submit ``case_dirs`` as one job array; return its :class:`Submission`.

    Writes ``<workdir>/slurm/batch-NNNN/{cases.txt, array.sbatch, logs/}``, runs
    ``sbatch --parsable array.sbatch`` there, then ``submission.json`` (atomically).
    ``task_command`` defaults to :func:`launch_command`. More cases than
    ``settings.max_array_size`` is an error here; :class:`SlurmExecutor` splits batches.
    """
    if not case_dirs:
        raise ValueError("submit_array: no case directories")
    if len(case_dirs) > settings.max_array_size:
        raise ConfigError(f"{len(case_dirs)} cases exceed slurm.max_array_size = "
                          f"{settings.max_array_size}")
    workdir = Path(workdir).resolve()
    dirs = [Path(d).resolve() for d in case_dirs]
    for d in dirs:
        if not d.is_dir():
            raise ConfigError(f"case directory {str(d)!r} does not exist")
    batch = _new_batch_dir(workdir)
    (batch / "logs").mkdir()
    script = render_array_script(dirs, settings, task_command or launch_command(settings), batch)
    write_atomic(batch / "cases.txt", cases_file_text(dirs))
    write_atomic(batch / "array.sbatch", script)
    argv = settings.command("sbatch") + ["--parsable", str(batch / "array.sbatch")]
    proc = run_command(argv, "sbatch")
    if proc.returncode != 0:
        raise SlurmError(f"sbatch failed (exit {proc.returncode}): {proc.stderr.strip()}",
                         argv=argv)
    job = parse_sbatch(proc.stdout)
    sub = Submission(job, {i: d for i, d in enumerate(dirs)}, time.time(), batch)
    write_atomic(batch / "submission.json", json.dumps(sub.to_json(), indent=1) + "\n")
    log.info("submitted %d case(s) as Slurm array %s (%s)", len(dirs), job, batch)
    return sub


_LOG_NAME = re.compile(r"^(\d+)_(\d+)\.out$")


def load_submissions(workdir: Path | str) -> list[Submission]:
    """Every submission recorded under ``<workdir>/slurm/``, oldest first.

    A batch directory without ``submission.json`` (the submitting process died between
    ``sbatch`` and writing it) is recovered from its task logs ``logs/JOB_INDEX.out`` once
    a task has started; until then it is skipped with a warning (its job, if any, will be
    found on a later run, or can be cancelled by name).
    """
    root = Path(workdir) / "slurm"
    subs = []
    for batch in sorted(root.glob("batch-*")):
        f = batch / "submission.json"
        if f.is_file():
            subs.append(Submission.from_json(json.loads(f.read_text())))
            continue
        if not (batch / "array.sbatch").is_file():
            continue
        jobs = {m.group(1) for p in (batch / "logs").glob("*.out")
                if (m := _LOG_NAME.match(p.name))}
        if len(jobs) == 1 and (batch / "cases.txt").is_file():
            dirs = [Path(ln) for ln in (batch / "cases.txt").read_text().splitlines() if ln]
            subs.append(Submission(jobs.pop(), dict(enumerate(dirs)),
                                   (batch / "array.sbatch").stat().st_mtime, batch))
            log.warning("recovered Slurm job %s of %s from its logs", subs[-1].job_id, batch)
        else:
            log.warning("%s has no submission.json and no task logs yet: if it was "
                        "submitted, its job is not tracked (scancel --name=...)", batch)
    return sorted(subs, key=lambda s: s.submitted_at)


def cancel(job_id: str | int, settings: SlurmSettings | None = None,
           array_index: int | None = None) -> None:
    """``scancel JOB`` or ``scancel JOB_INDEX``."""
    settings = settings or SlurmSettings()
    target = str(job_id) if array_index is None else f"{job_id}_{array_index}"
    argv = settings.command("scancel") + [target]
    proc = run_command(argv, "scancel")
    if proc.returncode != 0:
        raise SlurmError(f"scancel {target} failed: {proc.stderr.strip()}", argv=argv)


class SlurmError(AsdemError, RuntimeError):
    """A Slurm command failed (other than a bad setting, which is a ConfigError); the CLI
    reports it in one line and exits 3, like a failed simulation."""

    exit_code = 3

    def __init__(self, message: str, *, argv: list[str] | None = None) -> None:
        super().__init__(message)
        self.argv = argv or []
