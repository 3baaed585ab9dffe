"""Benchmark: fit + ANOVA + both reduction modes (backward, one-shot) + optimisation +
confirmation intervals at the optimum, for a 17-run 3-factor Box-Behnken with two
responses (the study's response-surface step). Prints JSON; target < 2 s.

Run: python bench/analysis.py [--repeats N]
"""

from __future__ import annotations

import json
import statistics
import time

import numpy as np
from _common import arg_parser

from orchestrator.analysis import fit_surface, reduce_terms
from orchestrator.design import Factor, box_behnken
from orchestrator.desirability import Goal, optimize
from orchestrator.intervals import confirmation_intervals


def table():
    fs = [Factor("soil.poisson", 0.05, 0.45), Factor("soil.shear_modulus", 5e8, 2.5e9),
          Factor("soil.restitution", 0.3, 0.7)]
    d = box_behnken(fs, center=5, seed=1)
    x = d.coded
    rng = np.random.default_rng(0)
    df = d.to_frame()
    df["velocity"] = 450 + 40 * x[:, 0] + 30 * x[:, 1] - 10 * x[:, 2] + 5 * x[:, 0] * x[:, 1] - 8 * x[:, 0] ** 2 + rng.normal(0, 2, 17)
    df["frequency"] = 17000 + 1200 * x[:, 0] + 800 * x[:, 1] + 1000 * x[:, 2] - 500 * x[:, 2] ** 2 + rng.normal(0, 100, 17)
    return df, fs


def once(df, fs) -> dict[str, float]:
    t0 = time.perf_counter()
    fits = {r: fit_surface(df, fs, r, model="quadratic") for r in ("velocity", "frequency")}
    t1 = time.perf_counter()
    red = {r: reduce_terms(f, alpha=0.10, mode="backward") for r, f in fits.items()}
    one = {r: reduce_terms(f, alpha=0.05, mode="oneshot") for r, f in fits.items()}
    t2 = time.perf_counter()
    opt = optimize(red, [Goal("velocity", "target", target=507), Goal("frequency", "target", target=18000)],
                   bounds_coded={"soil.restitution": (-1, 1.5)}, seed=0)
    t3 = time.perf_counter()
    for f in (*red.values(), *one.values()):
        confirmation_intervals(f, opt.coded, m=3)
    t4 = time.perf_counter()
    return {"fit_anova": t1 - t0, "reduce_both_modes": t2 - t1, "optimize": t3 - t2,
            "confirmation_intervals": t4 - t3, "total": t4 - t0}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    n = ap.parse_args().repeats
    df, fs = table()
    once(df, fs)  # warm-up (imports, caches)
    runs = [once(df, fs) for _ in range(n)]
    out = {"case": "BBD 3 factors, 17 runs, 2 responses, quadratic + backward (alpha-out 0.10) and one-shot "
                   "reduction + 2-target optimisation + confirmation intervals (m=3) for all four reduced models",
           "repeats": n, "target_s": 2.0}
    for k in runs[0]:
        vals = [r[k] for r in runs]
        out[k] = {"min_s": round(min(vals), 4), "median_s": round(statistics.median(vals), 4)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
