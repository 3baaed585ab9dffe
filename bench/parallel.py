"""Benchmark: throughput of the local pool, 2 jobs on 2 cores vs 1 job, on the same cases.

Renders N copies of a case (distinct seeds, so distinct cases) and runs them through
asdem's local executor with jobs=1, then jobs=2. Target: throughput ratio >= 1.8.

Run: python bench/parallel.py [--case cases/smoke.toml] [--cases 4]
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from _common import CASES, arg_parser, emit

from orchestrator.casedir import write_case_dir
from orchestrator.config import load_case
from orchestrator.executors.local import LocalExecutor
from orchestrator.render import render_case


def run(dirs: list[Path], jobs: int) -> float:
    statuses = []
    start = time.perf_counter()
    LocalExecutor(jobs=jobs).run(dirs, lambda d, rec, idx: statuses.append(rec.status))
    wall = time.perf_counter() - start
    assert statuses == ["ok"] * len(dirs), statuses
    return wall


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("--case", type=Path, default=CASES / "smoke.toml")
    ap.add_argument("--cases", type=int, default=4)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="asdem-parallel-"))
    walls = {}
    for jobs in (1, 2):
        dirs = [write_case_dir(render_case(load_case(args.case, [f"particles.seed={i + 1}", "protocol.early_stop=false"])),
                               work / f"j{jobs}-{i}") for i in range(args.cases)]
        walls[jobs] = run(dirs, jobs)
    emit({"benchmark": "parallel", "case": str(args.case), "cases": args.cases,
          "wall_1_job_s": walls[1], "wall_2_jobs_s": walls[2],
          "throughput_ratio": walls[1] / walls[2], "target": ">= 1.8"})


if __name__ == "__main__":
    main()
