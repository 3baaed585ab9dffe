"""The ensemble test of a lever that changes the packing: two `asdem noise` studies of the
same case and seeds, the baseline and the lever, compared index by index.

    python bench/ensemble.py BASELINE.json LEVER.json [--index velocity_threshold ...]

BASELINE.json and LEVER.json are `asdem noise --json` outputs. A lever that changes the
realisation of the soil (fill or compression protocol, shared packings, insertion) cannot
be judged run by run; it passes when, for every index, over the seeds (>= 8 each):

- the means differ by at most two standard errors of the difference, **and** by at most
  3 % of the baseline's mean;
- the lever's SD is at most 1.25 x the baseline's.

A lever that keeps the realisation (wave step, early stop, scheduling, or one that leaves
the soil as it was, such as a shorter hold of a soil at rest) is judged run by run instead:
on the seeds both studies ran, every index within 2 % of the baseline's. Both tests are
reported when the seeds match, and ``passed`` says which one the lever passed.

It also reports the cost: core seconds per run of each study (wall time x ranks) and
their ratio (meaningful only when both studies ran on an otherwise idle machine). Prints
JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import REPO, emit  # noqa: E402

DEFAULT_INDICES = ("velocity_threshold", "dominant_frequency", "plate_stress")
MIN_SEEDS = 8


def ensemble_test(base: dict, lever: dict) -> dict:
    """The test on two ``summarize`` results of one index (pure)."""
    n0, n1 = base["n"], lever["n"]
    if n0 < 2 or n1 < 2:
        return {"verdict": "too few seeds", "n": [n0, n1]}
    diff = lever["mean"] - base["mean"]
    se = math.sqrt(base["sd"] ** 2 / n0 + lever["sd"] ** 2 / n1)
    rel = abs(diff) / abs(base["mean"]) * 100
    sd_ratio = lever["sd"] / base["sd"] if base["sd"] > 0 else math.inf
    checks = {"within_2_se": abs(diff) <= 2 * se, "within_3_pct": rel <= 3.0, "sd_not_inflated": sd_ratio <= 1.25,
              "enough_seeds": min(n0, n1) >= MIN_SEEDS}
    return {"n": [n0, n1], "mean": [base["mean"], lever["mean"]], "sd": [base["sd"], lever["sd"]],
            "difference": diff, "se_difference": se, "difference_pct": rel, "sd_ratio": sd_ratio, **checks,
            "verdict": "pass" if all(checks.values()) else "fail"}


def pool_summaries(parts: list[dict]) -> dict:
    """n, mean and SD (n - 1 in the denominator, as ``summarize``) of the union of disjoint
    samples, from each sample's n, mean and SD alone (pure). Exactly what ``summarize``
    gives on the pooled values, so that studies on disjoint seeds can be joined after
    their runs are gone."""
    parts = [p for p in parts if p["n"]]
    n = sum(p["n"] for p in parts)
    if n == 0:
        return {"n": 0, "mean": None, "sd": None}
    mean = sum(p["n"] * p["mean"] for p in parts) / n
    # within-sample sums of squares plus each sample's offset from the pooled mean
    ss = sum((p["n"] - 1) * (p["sd"] or 0.0) ** 2 + p["n"] * (p["mean"] - mean) ** 2 for p in parts)
    return {"n": n, "mean": mean, "sd": math.sqrt(ss / (n - 1)) if n > 1 else None}


RUN_BY_RUN_PCT = 2.0


def run_by_run_test(base_runs: list[dict], lever_runs: list[dict], index: str) -> dict:
    """The largest relative difference of one index over the seeds both studies finished
    (pure): the test of a lever that keeps the realisation."""
    lever_by_seed = {r["seed"]: r for r in lever_runs if r.get("status") == "ok"}
    diffs = []
    for r in base_runs:
        other = lever_by_seed.get(r["seed"])
        if r.get("status") != "ok" or other is None:
            continue
        a, b = r["values"].get(index), other["values"].get(index)
        if a is None or b is None or a == 0:
            continue
        diffs.append(abs(b / a - 1) * 100)
    if not diffs:
        return {"seeds": 0, "verdict": "no common seeds"}
    worst = max(diffs)
    return {"seeds": len(diffs), "largest_pct": worst, "verdict": "pass" if worst <= RUN_BY_RUN_PCT else "fail"}


def compare(base: dict, lever: dict, indices: list[str] | None = None) -> dict:
    """Both tests of a lever on two `asdem noise --json` results (pure)."""
    indices = list(indices or DEFAULT_INDICES)
    tests = {name: ensemble_test(base["summary"][name], lever["summary"][name]) for name in indices}
    run_by_run = {name: run_by_run_test(base["runs"], lever["runs"], name) for name in indices}
    ensemble_pass = all(t["verdict"] == "pass" for t in tests.values())
    run_by_run_pass = all(t["verdict"] == "pass" for t in run_by_run.values())
    passed = [name for name, ok in (("run by run", run_by_run_pass), ("ensemble", ensemble_pass)) if ok]
    c0, c1 = base.get("core_seconds_per_run"), lever.get("core_seconds_per_run")
    return {"tests": tests, "run_by_run": run_by_run, "verdict": "pass" if ensemble_pass else "fail",
            "passed": passed or ["none"], "core_seconds_per_run": [c0, c1],
            "cost_ratio": c1 / c0 if c0 and c1 else None}


def noise_study(case: Path, seeds: int, first_seed: int, sets: list[str], workdir: Path,
                jobs: int | None = None) -> dict:
    """Run (or resume) `asdem noise` of ``case`` with ``--set`` overrides in ``workdir``;
    its JSON result."""
    out = workdir / "noise.json"
    argv = [sys.executable, "-m", "orchestrator.cli", "noise", str(case), "--seeds", str(seeds),
            "--first-seed", str(first_seed), "--workdir", str(workdir), "--json", str(out)]
    argv += [a for s in sets for a in ("--set", s)]
    if jobs:
        argv += ["--jobs", str(jobs)]
    # asdem's tables go to stderr: stdout is this benchmark's JSON
    done = subprocess.run(argv, cwd=REPO, stdout=sys.stderr)
    if done.returncode != 0:
        raise SystemExit(f"asdem noise of {case} in {workdir} failed (exit {done.returncode}; its message is "
                         f"above); the seeds it finished are kept in its store and a rerun resumes")
    return json.loads(out.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("baseline", type=Path)
    ap.add_argument("lever", type=Path)
    ap.add_argument("--index", action="append", default=None)
    args = ap.parse_args()
    base, lever = (json.loads(p.read_text()) for p in (args.baseline, args.lever))
    if base["seeds"] != lever["seeds"]:
        print(f"warning: different seeds ({base['seeds']} vs {lever['seeds']})", file=sys.stderr)
    emit({"baseline": str(args.baseline), "lever": str(args.lever), **compare(base, lever, args.index)})


if __name__ == "__main__":
    main()
