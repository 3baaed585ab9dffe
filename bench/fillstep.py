"""Benchmark: the fill time step. A packing is chaotic: any change of the fill step gives
another realisation of the same protocol, so the comparison is statistical. The same case
is packed with N seeds at the "auto" fill step and at a finer one, every seed running all
stages; the indices' means, scatter across seeds and the difference of the means (with
its standard error) say whether the auto step moves the indices beyond the seed scatter.

Run: python bench/fillstep.py [--case cases/demo.toml] [--seeds 6] [--fine-fraction 0.03] [--jobs N]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from _common import CASES, emit

from orchestrator import config as cfg
from orchestrator.casedir import write_case_dir
from orchestrator.config import load_case
from orchestrator.executors.local import LocalExecutor
from orchestrator.render import render_case

INDICES = ("velocity", "dominant_frequency", "plate_stress")


def run_seeds(case_file: Path, work: Path, label: str, fill_step: str, seeds: int,
              jobs: int | None) -> tuple[float, list[dict]]:
    dirs = [write_case_dir(render_case(load_case(case_file, [f"particles.seed={s}", f"protocol.fill_time_step={fill_step}"])),
                           work / f"{label}-seed{s}") for s in range(1, seeds + 1)]
    rows: list[dict] = []

    def finished(case_dir: Path, record, indices) -> None:
        rows.append({"case": case_dir.name, "status": record.status,
                     "velocity": (indices or {}).get("velocity"),
                     "dominant_frequency": (indices or {}).get("dominant_frequency"),
                     "plate_stress": record.packing.get("plate_stress"),
                     "packing_s": record.stages[0].wall_time if record.stages else None})

    start = time.perf_counter()
    LocalExecutor(jobs=jobs).run(dirs, finished)
    return time.perf_counter() - start, sorted(rows, key=lambda r: r["case"])


def stats(rows: list[dict], key: str) -> dict:
    values = [r[key] for r in rows if r["status"] == "ok" and r[key] is not None]
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else float("nan")
    return {"mean": mean, "sd": sd, "cv": sd / mean, "n": len(values)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=Path, default=CASES / "demo.toml")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--fine-fraction", type=float, default=0.03,
                    help="the finer fill step, as a fraction of the Rayleigh time step")
    ap.add_argument("--jobs", type=int, default=None, help="concurrent cases (default: one per core)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="asdem-fillstep-"))
    base = load_case(args.case)
    rayleigh = cfg.critical_time_step(base)
    steps = {"auto": cfg.fill_time_step(base), "fine": float(f"{args.fine_fraction * rayleigh:.2g}")}
    walls, rows = {}, {}
    for label, dt in steps.items():
        walls[label], rows[label] = run_seeds(args.case, work, label, repr(dt), args.seeds, args.jobs)
    compare = {}
    for key in INDICES:
        a, f = stats(rows["auto"], key), stats(rows["fine"], key)
        se = (a["sd"] ** 2 / a["n"] + f["sd"] ** 2 / f["n"]) ** 0.5
        compare[key] = {"auto": a, "fine": f, "mean_rel_diff": (a["mean"] - f["mean"]) / f["mean"],
                        "diff_over_standard_error": (a["mean"] - f["mean"]) / se if se else None}
    emit({"benchmark": "fillstep", "case": str(args.case), "seeds": args.seeds, "rayleigh_time_step": rayleigh,
          "fill_time_step": steps, "wall_s": walls, "compare": compare, "rows": rows, "workdir": str(work)})


if __name__ == "__main__":
    main()
