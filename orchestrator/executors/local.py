"""The local executor: a bounded pool of LIGGGHTS runs on this machine.

Each case runs in its own directory (``launch.run_case``); at most ``jobs`` at once, so
``jobs x ranks_per_case`` never exceeds the cores unless the user asks for it. Results come
back to the caller's thread (the store is written from one thread only).
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from orchestrator import launch
from orchestrator.evaluate import evaluate
from orchestrator.executors.base import Executor, OnCaseFinished, OnCaseStarted
from orchestrator.models import RunRecord

#: statuses worth another attempt (a missing binary or bad output will not improve)
RETRYABLE = ("failed", "timeout", "lost-particles")


def default_jobs(ranks_per_case: int = 1, processes_per_case: int = 1) -> int:
    """Cores / (ranks x processes per case), at least 1: no oversubscription."""
    return max(1, (os.cpu_count() or 1) // max(1, ranks_per_case * processes_per_case))


@dataclass
class LocalExecutor(Executor):
    jobs: int | None = None
    ranks_per_case: int = 1
    #: LIGGGHTS processes a case runs at once (2 with early stop: its wave runs side by side)
    processes_per_case: int = 1
    timeout: float = 1800.0
    retries: int = 0
    name: str = "local"

    def _run_one(self, case_dir: Path, slots: launch.CoreSlots | None) -> tuple[RunRecord, dict | None]:
        for attempt in range(self.retries + 1):
            record = launch.run_case(case_dir, timeout=self.timeout, ranks=self.ranks_per_case, slots=slots)
            record, indices = evaluate(case_dir, record)
            if record.status not in RETRYABLE or launch.stopping():
                break
        return record, indices

    def for_single_process(self) -> "LocalExecutor":
        # a packing is one LIGGGHTS process (no side-by-side wave runs): fill the cores
        return dataclasses.replace(self, processes_per_case=1)

    def run(self, case_dirs: Sequence[Path], on_finished: OnCaseFinished,
            on_started: OnCaseStarted | None = None) -> None:
        """Run every case; call ``on_finished`` in this thread as each ends."""
        if self.jobs is None and self.processes_per_case > 1:
            # cases whose stages differ in width (one packing process, then a wave pair):
            # one case per core, each stage taking the cores it uses from a shared count
            cores = os.cpu_count() or 1
            jobs, slots = max(1, cores // self.ranks_per_case), launch.CoreSlots(cores)
        else:
            jobs, slots = self.jobs or default_jobs(self.ranks_per_case, self.processes_per_case), None
        pending = list(case_dirs)
        launch.allow_starts()
        with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="asdem-case") as pool:
            running: dict[Future, Path] = {}
            try:
                while pending or running:
                    while pending and len(running) < jobs:
                        case_dir = pending.pop(0)
                        if on_started:
                            on_started(case_dir)
                        running[pool.submit(self._run_one, case_dir, slots)] = case_dir
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in done:
                        case_dir = running.pop(fut)
                        record, indices = fut.result()
                        on_finished(case_dir, record, indices)
            except BaseException:
                # Ctrl-C: let the running cases be killed with us (launch kills their
                # process groups on the way out); queued ones never start
                pending.clear()
                for fut in running:
                    fut.cancel()
                launch.kill_running()
                raise
