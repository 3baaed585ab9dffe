"""Benchmark: the wave time step. One compressed packing of a case; both wave runs
repeated from its restart at several wave time steps; indices compared with those at
1e-8 s (the study's step). Confirms the "auto" wave step (a few per cent of the Rayleigh
time) gives the study's indices for a fraction of the cost.

Run: python bench/timestep.py [--case cases/demo.toml]
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from _common import CASES, arg_parser, emit

from orchestrator import config as cfg
from orchestrator.casedir import write_case_dir
from orchestrator.config import load_case
from orchestrator.launch import run_case
from orchestrator.render import render_case, render_packing
from orchestrator.evaluate import case_indices

STEPS = [1e-8, 2e-8, 5e-8, 1e-7, 2e-7, 5e-7, 1e-6]


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("--case", type=Path, default=CASES / "demo.toml")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="asdem-timestep-"))
    base = load_case(args.case, ["protocol.early_stop=false"])
    # one compressed packing; every wave step starts from it (re-assigned soil, relaxed)
    packing = write_case_dir(render_packing(base, "compressed"), work / "packing")
    assert run_case(packing).ok
    rows = []
    for dt in STEPS:
        # the record is sampled every max(dt, 1e-7 s): a sample is a whole number of steps
        case = load_case(args.case, ["protocol.early_stop=false", f"protocol.wave_time_step={dt}",
                                     f"receiver.sampling_interval={max(dt, 1e-7)}"])
        d = write_case_dir(render_case(case, packing_key="bench", level="compressed"), work / f"dt{dt:g}")
        shutil.copy(packing / "packing.restart", d / "packing.restart")
        start = time.perf_counter()
        rec = run_case(d)
        wall = time.perf_counter() - start
        ind = case_indices(d) if rec.ok else None
        rows.append({"wave_time_step": dt, "fraction_of_rayleigh": dt / cfg.critical_time_step(case),
                     "status": rec.status, "wall_s": wall,
                     "wave_s": sum(s.wall_time for s in rec.stages[1:]),
                     "velocity": ind.velocity if ind else None,
                     "dominant_frequency": ind.dominant_frequency if ind else None,
                     "first_peak_amplitude": ind.first_peak_amplitude if ind else None})
    ref = rows[0]
    for r in rows:
        for k in ("velocity", "dominant_frequency", "first_peak_amplitude"):
            r[f"{k}_rel_diff"] = (r[k] - ref[k]) / ref[k] if r[k] is not None and ref[k] else None
    auto = cfg.wave_time_step(load_case(args.case))
    emit({"benchmark": "timestep", "case": str(args.case), "auto_wave_time_step": auto,
          "rayleigh_time_step": cfg.critical_time_step(base), "rows": rows})


if __name__ == "__main__":
    main()
