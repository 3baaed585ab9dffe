"""Progress of a batch of cases: a live rich bar (done / running / failed, ETA) on a
terminal, one plain line per case otherwise (logs, CI)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class CaseProgress:
    def __init__(self, title: str, total: int, console: Console | None = None, live: bool | None = None) -> None:
        self.console = console or Console(stderr=True)
        self.live = self.console.is_terminal if live is None else live
        self.title, self.total = title, total
        self.done = self.failed = self.running = 0
        self.start = time.monotonic()
        self._progress: Progress | None = None

    def __enter__(self) -> "CaseProgress":
        if self.live and self.total:
            self._progress = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("running {task.fields[running]}  failed {task.fields[failed]}"),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                console=self.console, transient=False)
            self._progress.start()
            self._task = self._progress.add_task(self.title, total=self.total, running=0, failed=0)
        elif self.total:
            self.console.print(f"{self.title}: {self.total} case(s) to run", highlight=False)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress:
            self._progress.stop()

    def started(self, case_dir: Path) -> None:
        self.running += 1
        self._update()

    def finished(self, case_dir: Path, status: str, reason: str, wall_time: float, summary: str = "") -> None:
        self.running = max(0, self.running - 1)
        self.done += 1
        if status != "ok":
            self.failed += 1
        if self._progress:
            self._update(advance=1)
            if status != "ok":
                self._progress.console.print(f"[red]{Path(case_dir).name}: {status}[/] ({reason})", highlight=False)
        else:
            elapsed = time.monotonic() - self.start
            eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
            line = (f"[{self.done}/{self.total}] {Path(case_dir).name} {status} in {wall_time:.1f} s"
                    + (f" ({reason})" if status != "ok" else f" {summary}") + f"  failed {self.failed}, ETA {eta:.0f} s")
            print(line, file=sys.stderr, flush=True)

    def _update(self, advance: int = 0) -> None:
        if self._progress:
            self._progress.update(self._task, advance=advance, running=self.running, failed=self.failed)
