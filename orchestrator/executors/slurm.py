"""Run cases on Slurm: one job array per batch of pending cases.

How it fits (see docs/slurm.md for the user's side); the module is in three parts, and
this one re-exports the public names of the other two:

- :mod:`orchestrator.slurm_settings`: :class:`SlurmSettings`, the scheduler settings
  (validated; bad values raise :class:`~orchestrator.errors.ConfigError` naming the field
  and the value).
- :mod:`orchestrator.executors.slurm_parsers` (pure): :func:`parse_squeue` and
  :func:`parse_sacct` parse the machine-readable outputs, :func:`classify` maps a Slurm
  state to one of ``pending | running | done | failed | cancelled | timeout``.
- :mod:`orchestrator.executors.slurm_submit`: :func:`render_array_script` (pure) and
  :func:`submit_array` (``sbatch``, a fresh ``<workdir>/slurm/batch-NNNN/`` with
  ``submission.json``), :func:`load_submissions`, :func:`cancel`.
- here: :class:`StatusPoller` queries Slurm at most once per ``poll_interval_s``;
  :class:`SlurmExecutor.run` adopts earlier submissions (resume, even from another submit
  host process), submits the rest as arrays, polls, and calls ``on_finished`` per case.

Conventions: times in seconds; job ids are strings (``"123"``), array indices ints; a task
is identified by ``(job_id, array_index)`` (``array_index`` is ``None`` for a plain job).
A task's Slurm state says whether the *task* ran to the end; the *case's* outcome is the
``run.json`` that ``python -m orchestrator.launch`` writes into the case directory. The
template makes a task exit 0 exactly when ``run.json`` was written, so ``COMPLETED`` means
"read run.json", anything else means "the job died; record the Slurm state".
"""


from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.casedir import RUN_JSON
from orchestrator.executors.slurm_parsers import (  # noqa: F401 (re-exported)
    MISSING, TERMINAL, Category, SlurmTaskState, TaskKey, classify, parse_elapsed, parse_sacct, parse_sbatch,
    parse_squeue)
from orchestrator.executors.slurm_submit import (  # noqa: F401 (re-exported)
    CASE_DIR_TOKEN, TEMPLATE_NAME, SlurmError, Submission, array_spec, cancel, cases_file_text, launch_command,
    load_submissions, packaged_template_dir, render_array_script, run_command, submit_array, task_command_text)
from orchestrator.slurm_settings import SlurmSettings, time_limit_seconds  # noqa: F401 (re-exported)

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- polling

class StatusPoller:
    """Query Slurm for submissions' task states, at most once per ``poll_interval_s``.

    A call that comes sooner waits (``sleep``) until the interval has passed, so a loop
    that calls :meth:`poll` cannot hammer the controller. ``clock``/``sleep`` are
    injectable for tests. See :class:`SlurmSettings` ``status`` for the sources.
    """

    def __init__(self, settings: SlurmSettings, *,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.settings = settings
        self._clock = clock
        self._sleep = sleep
        self._last: float | None = None
        self._sacct_works: bool | None = None if settings.status != "squeue" else False
        self.queries = 0  # number of poll rounds that reached Slurm (for tests)

    def _wait_turn(self) -> None:
        if self._last is not None:
            wait = self._last + self.settings.poll_interval_s - self._clock()
            if wait > 0:
                self._sleep(wait)
        self._last = self._clock()
        self.queries += 1

    def _squeue(self, job_ids: list[str]) -> dict[TaskKey, SlurmTaskState]:
        argv = self.settings.command("squeue") + [
            "-h", "-r", "-t", "all", "-j", ",".join(job_ids), "-o", "%i|%T|%M"]
        proc = run_command(argv, "squeue")
        if proc.returncode != 0:
            if "Invalid job id" in proc.stderr:  # none of the jobs is known any more
                return {}
            raise SlurmError(f"squeue failed (exit {proc.returncode}): {proc.stderr.strip()}",
                             argv=argv)
        return parse_squeue(proc.stdout)

    def _sacct(self, job_ids: list[str]) -> dict[TaskKey, SlurmTaskState]:
        if self._sacct_works is False:
            return {}
        argv = self.settings.command("sacct") + [
            "-n", "-P", "-X", "-j", ",".join(job_ids), "--format=JobID,State,ExitCode,Elapsed"]
        proc = run_command(argv, "sacct")
        if proc.returncode != 0:
            if self.settings.status == "sacct":
                raise SlurmError(f"sacct failed (exit {proc.returncode}): "
                                 f"{proc.stderr.strip()}", argv=argv)
            # e.g. "Slurm accounting storage is disabled" (no slurmdbd): squeue only.
            log.info("sacct unusable (%s); using squeue only", proc.stderr.strip())
            self._sacct_works = False
            return {}
        self._sacct_works = True
        return parse_sacct(proc.stdout)

    def poll(self, submissions: Iterable[Submission]) -> dict[Path, SlurmTaskState]:
        """State of every task of ``submissions``, keyed by case directory.

        If a case appears in several submissions, the latest submission wins. A task no
        source knows is COMPLETED if its case has a ``run.json`` newer than the submission,
        else ``MISSING`` (category ``cancelled``).
        """
        subs = sorted(submissions, key=lambda s: s.submitted_at)
        if not subs:
            return {}
        job_ids = list(dict.fromkeys(s.job_id for s in subs))
        self._wait_turn()
        if self.settings.status == "sacct":
            states = self._sacct(job_ids)
            missing = [j for j in job_ids if not _all_known(states, subs, j)]
            if missing:
                states = {**self._squeue(missing), **states}
        else:
            states = self._squeue(job_ids)
            missing = [j for j in job_ids if not _all_known(states, subs, j)]
            if missing:
                # squeue forgets finished jobs after MinJobAge; sacct remembers them.
                states = {**self._sacct(missing), **states}
        out: dict[Path, SlurmTaskState] = {}
        for s in subs:
            for idx, case in s.task_map.items():
                st = states.get((s.job_id, idx))
                if st is None:
                    st = _forgotten(s, idx, Path(case))
                out[Path(case)] = st
        return out


#: Slack (s) for clock differences between the submit host and the file server.
RUN_JSON_CLOCK_SLACK_S = 5.0


def _forgotten(sub: Submission, idx: int, case: Path) -> SlurmTaskState:
    """A task neither squeue nor sacct knows: finished long ago (squeue forgets after
    ``MinJobAge``, default 300 s) or cancelled while pending. The job script deletes
    ``run.json`` when it starts, so a ``run.json`` newer than the submission is this
    task's result: COMPLETED. Otherwise MISSING (category ``cancelled``)."""
    try:
        mtime = (case / RUN_JSON).stat().st_mtime
    except OSError:
        mtime = None
    if mtime is not None and mtime >= sub.submitted_at - RUN_JSON_CLOCK_SLACK_S:
        return SlurmTaskState(sub.job_id, idx, "COMPLETED",
                              "COMPLETED (from run.json; Slurm no longer knows the job)")
    return SlurmTaskState(sub.job_id, idx, MISSING, MISSING)


def _all_known(states: Mapping[TaskKey, SlurmTaskState], subs: list[Submission], job: str) -> bool:
    return all((job, i) in states for s in subs if s.job_id == job for i in s.task_map)


# --------------------------------------------------------------------------- executor

OnFinished = Callable[[Path, SlurmTaskState], None]
StoreSubmission = Callable[[Submission], None]


@dataclass
class SlurmExecutor:
    """Run case directories on Slurm and report each outcome once.

    ``workdir`` holds the batch directories (``<workdir>/slurm/batch-NNNN``); the case
    directories are expected to be already rendered. ``task_command`` defaults to
    :func:`launch_command`.
    """

    settings: SlurmSettings
    workdir: Path
    task_command: Sequence[str] | None = None
    poller: StatusPoller | None = None
    submissions: list[Submission] = field(default_factory=list)  # made by this executor
    max_poll_failures: int = 10  # consecutive failed status queries before giving up

    def run(
        self,
        case_dirs: Sequence[Path | str],
        on_finished: OnFinished,
        store_submission: StoreSubmission | None = None,
        known_submissions: Iterable[Submission] = (),
    ) -> None:
        """Bring every case in ``case_dirs`` to a terminal Slurm state; report each.

        Resume rule, per case, using the newest of ``known_submissions`` that lists it
        (from the store, or :func:`load_submissions`):

        - task still pending/running -> adopted, not resubmitted (the submit host went
          away and came back);
        - task ``COMPLETED`` -> reported at once (``on_finished``): the job finished while
          nobody was watching;
        - task cancelled / failed / timed out / MISSING -> that state is reported, then the
          case is submitted again;
        - no submission -> submitted.

        New submissions go out as arrays of at most ``max_array_size`` tasks with the ``%N``
        limit, and each is given to ``store_submission`` right after ``sbatch`` returned.
        Then the tasks are polled (every ``poll_interval_s``) until all are terminal, and
        ``on_finished(case_dir, state)`` is called once per task as it ends. The callee
        reads ``run.json`` when ``state.category == "done"`` and otherwise records
        ``state.state`` (the Slurm state); ``(state.job_id, state.array_index)`` identifies
        the attempt (a report of an old attempt may repeat one recorded earlier).

        Stopping this (Ctrl-C) leaves the jobs running; rerun with the same
        ``known_submissions`` to pick them up.
        """
        cases = [Path(d).resolve() for d in case_dirs]
        poller = self.poller or StatusPoller(self.settings)
        self.poller = poller
        known = sorted(known_submissions, key=lambda s: s.submitted_at)
        latest: dict[Path, Submission] = {}
        for s in known:
            for c in s.task_map.values():
                latest[Path(c).resolve()] = s
        adopted = [latest[c] for c in cases if c in latest]
        watch: dict[Path, tuple[str, int]] = {}
        to_submit: list[Path] = []
        if adopted:
            adopted_subs = list({id(s): s for s in adopted}.values())
            states = self._poll(poller, _restrict(adopted_subs, set(cases)))
            for c in cases:
                st = states.get(c)
                if c not in latest or st is None:
                    to_submit.append(c)
                elif not st.terminal:
                    watch[c] = (st.job_id, st.array_index)
                elif st.category == "done":
                    on_finished(c, st)
                else:
                    on_finished(c, st)
                    to_submit.append(c)
        else:
            to_submit = cases
        live: list[Submission] = [s for s in adopted if any(c in watch for c in _cases(s))]
        size = self.settings.max_array_size
        for i in range(0, len(to_submit), size):
            chunk = to_submit[i:i + size]
            sub = submit_array(chunk, self.settings, self.workdir, self.task_command)
            self.submissions.append(sub)
            if store_submission is not None:
                store_submission(sub)
            live.append(sub)
            for idx, c in sub.task_map.items():
                watch[Path(c)] = (sub.job_id, idx)
        # Poll only the tasks being watched (the newest attempt of each case).
        while watch:
            states = self._poll(poller, _restrict(live, set(watch)))
            for c, st in states.items():
                if c in watch and (st.job_id, st.array_index) == watch[c] and st.terminal:
                    del watch[c]
                    on_finished(c, st)


    def _poll(self, poller: StatusPoller, subs: list[Submission]) -> dict[Path, SlurmTaskState]:
        """``poller.poll``, retrying a failed squeue/sacct (controller restarting, network
        blip) up to ``max_poll_failures`` times in a row (the poller spaces the calls)."""
        for attempt in range(1, self.max_poll_failures + 1):
            try:
                return poller.poll(subs)
            except SlurmError as e:
                if attempt == self.max_poll_failures:
                    raise
                log.warning("Slurm status query failed (%d/%d): %s", attempt,
                            self.max_poll_failures, e)
        raise AssertionError("unreachable")


def _cases(s: Submission) -> list[Path]:
    return [Path(c).resolve() for c in s.task_map.values()]


def _restrict(subs: Iterable[Submission], cases: set[Path]) -> list[Submission]:
    """The submissions reduced to the tasks of ``cases`` (the rest is not asked about)."""
    out = []
    for s in subs:
        tm = {i: c for i, c in s.task_map.items() if Path(c).resolve() in cases}
        if tm:
            out.append(Submission(s.job_id, tm, s.submitted_at, s.batch_dir))
    return out
