"""A pretend executor: no LIGGGHTS, each case's indices come from a given function of its
parameters.

It exercises everything around the simulation (planning, rendering, shared packings,
the store, resume, the analysis) against a known truth, so a pipeline test can check the
pipeline's decisions: the screening keeps the factors the function depends on, the
optimum hits the targets. It reads the rendered ``case.json`` like the real executors and
reports through the same :class:`~orchestrator.executors.base.Executor` interface.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from orchestrator import casedir
from orchestrator.executors.base import Executor, OnCaseFinished, OnCaseStarted
from orchestrator.indices import IndexSettings
from orchestrator.models import RunRecord

#: parameters (case.json ``parameters``) -> {response: value}
ResponseModel = Callable[[dict[str, Any]], dict[str, float]]


@dataclass
class FakeExecutor(Executor):
    """Runs nothing. ``model`` gives the indices of a case from its parameters; the cases
    whose 1-based order among the cases 'run' is in ``fail`` fail with an ``ERROR:`` line.
    A shared packing gets a restart holding its key, so the cache checks apply."""

    model: ResponseModel
    fail: set[int] = field(default_factory=set)
    #: the packing the fake reports for every case
    packing: dict[str, float] = field(default_factory=lambda: {"plate_stress": 1e6, "compression_ratio": 0.12})
    name: str = "fake"
    #: ids of the cases run and of the packings made, in order
    ran: list[str] = field(default_factory=list)
    packings: list[str] = field(default_factory=list)

    def run(self, case_dirs: Sequence[Path], on_finished: OnCaseFinished,
            on_started: OnCaseStarted | None = None) -> None:
        for d in map(Path, case_dirs):
            meta = casedir.read_case_json(d)
            if meta.get("kind") == "packing":
                (d / meta["restart"]).write_bytes(meta["case_id"].encode())
                self.packings.append(meta["case_id"])
                record = RunRecord(meta["case_id"], "ok", "finished", 0.1, 0)
                casedir.write_run_record(d, record)
                on_finished(d, record, None)
                continue
            if meta.get("shared_packing"):
                restart = casedir.FILLED_RESTART if meta["shared_packing_level"] == "fill" else casedir.RESTART_FILE
                if not (d / restart).is_file():
                    raise RuntimeError(f"{d}: case started without its shared packing ({restart})")
            self.ran.append(meta["case_id"])
            if on_started:
                on_started(d)
            if len(self.ran) in self.fail:
                on_finished(d, RunRecord(meta["case_id"], "failed", "injected failure", 0.1, 1, "ERROR: boom"), None)
                continue
            indices: dict[str, Any] = dict(self.model(meta["parameters"]))
            # as the real evaluate(): the indices say which settings computed them
            indices["flags"] = []
            indices["settings"] = IndexSettings.filled(meta.get("indices"))
            on_finished(d, RunRecord(meta["case_id"], "ok", "finished", 0.1, 0, packing=dict(self.packing)), indices)
