"""Benchmark: asdem's levers vs the study's protocol, on the demo calibration's design.

Configurations of the same design, run one after another in one sitting:

- ``study``: every case fills, settles and compresses its own packing, then runs both
  wave runs at a fixed 1e-8 s step for the full record, one case after another (jobs=1).
  (The fill runs at asdem's auto fill step here too: a 1e-8 s fill took 31 min for one
  demo case, and another fill step is another packing, so no per-case comparison.)
- ``fresh``: the demo's settings: every case packs its own, auto wave step, the local
  pool on all cores (early stop as the demo case says). Same packings as ``study``: its
  differences are the levers'.
- ``fill``: the levers plus shared settled fills (``reuse_packings = "fill"``): one fill
  per distinct (friction, rolling friction, restitution), compressed by each case with its
  own soil.
- ``compressed``: the levers plus shared compressed packings (one per distinct
  ``packing_soil``), re-assigned and relaxed by each case.
- ``one_packing``: shared compressed packings with ``packing_soil = []``: one packing per
  seed for the whole design (the most sharing possible).
- ``seed2``: ``fresh`` with packing seed 2: the protocol's own seed-to-seed scatter, the
  yardstick for any lever that changes the packing.
- ``literal``: the study's literal protocol, every step at 1e-8 s (fill, compression and
  hold too), its own packing per case, the whole record, one case at a time. Only
  ``--literal-cases`` of the design's points run (in full: 40-50 min each on the demo
  bench); the design's cost is their mean times the design's runs. Every literal case
  runs the same fill, hold and wave steps, but its soil sets the stroke and the cost of a
  step (bench/literalcost.py splits a kept run's cost by phase and corrects the mean for
  the design's strokes). Its fill is another realisation, so it is compared by cost
  only; its ensemble equivalence comes from bench/fillstep.py (a fill step at 3 % of the
  Rayleigh time against "auto"). ``--literal-json`` reuses an earlier measurement.

For each configuration: wall time and speedup over ``study`` (target >= 20x), mean and
largest relative difference of each index against ``study`` run by run (target <= 2 %),
and the screening's conclusions (factors significant per response, factors kept, coded
effects) against the study's. The study protocol on the whole calibration would take
hours here, so by default this runs the screening design (12 runs); --stage surface adds
the Box-Behnken.

Run: python bench/protocol.py [--stage screening|surface] [--configs study,fresh,fill,...]
     python bench/protocol.py --configs literal --literal-cases 2 > literal.json
     python bench/protocol.py --configs fresh,fill --literal-json literal.json
     python bench/protocol.py --configs literal,fresh --literal-runs 3 --bracket

``--bracket`` runs ``fresh`` before the first literal case and after each one, and sets
each case against the mean of the fresh runs either side of it: the machine's speed
drifts over a sitting, by up to ~20 % here, which a ratio of two measurements an hour
apart would take for the protocol's.
"""

from __future__ import annotations

import json
import re
import tempfile
import time
from pathlib import Path

from _common import CASES, arg_parser, emit
import pandas as pd
from rich.console import Console

from orchestrator import calibrate as pipeline
from orchestrator.campaign import design_cases, load_campaign, screening_design
from orchestrator.store import Store

#: reuse: reuse_packings; jobs: local jobs (None: asdem's default); set: base-case
#: overrides; campaign: extra top-level campaign-file lines
CONFIGS = {
    "study": {"reuse": "none", "jobs": 1,
              "set": ["protocol.wave_time_step=1e-8", "protocol.early_stop=false"]},
    "fresh": {"reuse": "none"},
    "fill": {"reuse": "fill"},
    "compressed": {"reuse": "compressed"},
    "one_packing": {"reuse": "compressed", "campaign": ["packing_soil = []"]},
    "seed2": {"reuse": "none", "campaign": ["seeds = [2]"]},
    # the study's literal protocol: the fill, the compression and the hold at 1e-8 s too;
    # too slow for the whole design, so only --literal-cases of it run, in full
    "literal": {"reuse": "none", "jobs": 1, "timeout": 86400,
                "set": ["protocol.fill_time_step=1e-8", "protocol.wave_time_step=1e-8",
                        "protocol.early_stop=false"]},
}
DEFAULT_CONFIGS = "study,fresh,fill,one_packing,seed2"
INDICES = ("velocity", "dominant_frequency", "plate_stress")
RESPONSES = ("velocity", "dominant_frequency")


def campaign_file(work: Path, name: str, conf: dict) -> Path:
    text = (CASES / "demo-calibration.toml").read_text()
    text = text.replace('base_case = "demo.toml"', f'base_case = "{CASES / "demo.toml"}"')
    lines = "\n".join([f'reuse_packings = "{conf["reuse"]}"', *conf.get("campaign", [])])
    text = re.sub(r"^reuse_packings = .*$", lambda _: lines, text, flags=re.M)
    if conf.get("jobs"):
        text = text.replace('kind = "local"', f'kind = "local"\njobs = {conf["jobs"]}')
    if conf.get("timeout"):
        text = re.sub(r"^timeout = .*$", f"timeout = {conf['timeout']}", text, flags=re.M)
    path = work / name / "campaign.toml"
    if path.exists() and path.read_text() != text:
        raise SystemExit(f"{path}: exists with other settings")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def run(work: Path, name: str, stage: str, label: str | None = None) -> tuple[float, dict, dict]:
    """Wall time, index rows by (stage, run) and the screening's conclusions of one
    configuration, from an empty store in ``work/label`` (``label``: a repeat's directory)."""
    conf = CONFIGS[name]
    loaded = load_campaign(campaign_file(work, label or name, conf), conf.get("set", []))
    start = time.perf_counter()
    # flagged or failed runs are counted, not fatal: the comparison is over the pairs both have
    pipeline.calibrate(loaded, pipeline.RunOptions(until=stage, live_progress=False, drop_failed=True),
                       console=Console(stderr=True))
    wall = time.perf_counter() - start
    with Store(loaded.store_path) as store:
        table = store.results_table()
        concluded = conclusions((store.stage("screening") or {}).get("result") or {}, loaded.campaign.alpha)
    rows = {(r.stage, r.run): {**{k: getattr(r, k) for k in INDICES}, "status": r.status}
            for r in table.itertuples()}
    return wall, rows, concluded


def run_literal(work: Path, stage: str, runs: list[int], jobs: int) -> dict:
    """Run the design's ``runs`` (run numbers, first seed) under the literal protocol, in
    full, ``jobs`` at a time; their wall times, and the design's estimated cost at one
    case at a time (the mean case times the design's runs). Cases already finished in
    ``work/literal`` are not rerun (a bracketed sitting runs them one call at a time)."""
    conf = {**CONFIGS["literal"], "jobs": jobs}
    loaded = load_campaign(campaign_file(work, "literal", conf), conf["set"])
    if stage != "screening":
        raise SystemExit("--literal-cases runs the screening design only")
    planned = design_cases(loaded, "screening", screening_design(loaded.campaign))
    # distinct design points (their soils set the stroke and a step's cost), on the first seed
    by_run = {p.run: p for p in planned if p.replicate == 1}
    unknown = [r for r in runs if r not in by_run]
    if unknown:
        raise SystemExit(f"--literal-runs {unknown}: the screening design has runs 1..{max(by_run)}")
    chosen = [by_run[r] for r in runs]
    start = time.perf_counter()
    with Store(loaded.store_path) as store:
        pipeline.run_stage_cases(loaded, store, "screening", chosen,
                                 pipeline.RunOptions(live_progress=False), Console(stderr=True))
        table = store.results_table()
    wall = time.perf_counter() - start
    cases = []
    for p in chosen:
        record = json.loads((pipeline.case_dir_for(loaded, p.case_id) / "run.json").read_text())
        row = table[table.case_id == p.case_id].iloc[0]
        cases.append({"run": p.run, "seed": p.seed, "status": record["status"], "wall_s": record["wall_time"],
                      "stages_s": {s["deck"]: s["wall_time"] for s in record.get("stages", [])},
                      **{k: (None if pd.isna(row[k]) else float(row[k])) for k in INDICES}})
    mean_case = sum(c["wall_s"] for c in cases) / len(cases)
    return {"cases": cases, "jobs": jobs, "wall_s": wall, "design_runs": len(planned),
            "mean_case_s": mean_case, "design_estimate_s": mean_case * len(planned)}


def run_bracketed(work: Path, stage: str, runs: list[int], jobs: int) -> tuple[dict, dict, tuple]:
    """The literal cases one at a time, each between two runs of ``fresh`` from empty
    stores (fresh, case, fresh, case, ..., fresh). The machine's speed drifts over a
    sitting of hours (the same literal deck took 2574-3005 s alone in three sittings), and
    a ratio is only as good as the likeness of its two sides' conditions: each case is set
    against the mean of the fresh runs on either side of it. Returns the literal result,
    the bracket (every fresh wall time, each case's ratio, their mean) and the first fresh
    run's (wall, rows, conclusions), the reference of the other comparisons."""
    fresh_runs = [run(work, "fresh", stage, "fresh")]
    literal = None
    for i in range(1, len(runs) + 1):  # the cases run so far, the i-th new (run_literal skips done ones)
        literal = run_literal(work, stage, runs[:i], jobs)
        fresh_runs.append(run(work, "fresh", stage, f"fresh-{i + 1}"))
    literal["wall_s"] = sum(c["wall_s"] for c in literal["cases"])  # one at a time, fresh runs between
    fresh_walls = [w for w, _, _ in fresh_runs]
    per_case = []
    for i, case in enumerate(literal["cases"]):
        around = (fresh_walls[i] + fresh_walls[i + 1]) / 2
        per_case.append({"run": case["run"], "wall_s": case["wall_s"], "fresh_around_s": fresh_walls[i:i + 2],
                         "speedup": case["wall_s"] * literal["design_runs"] / around})
    ratios = [c["speedup"] for c in per_case]
    bracket = {"fresh_wall_s": fresh_walls, "cases": per_case, "speedup_mean": sum(ratios) / len(ratios),
               "fresh_drift": max(fresh_walls) / min(fresh_walls)}
    return literal, bracket, fresh_runs[0]


def rel_diff(a: dict, b: dict) -> dict:
    """Mean and largest |a - b| / |b| of each index over the runs ok in both."""
    out = {}
    for key in INDICES:
        diffs = [abs(a[k][key] - b[k][key]) / abs(b[k][key]) for k in a
                 if k in b and a[k]["status"] == b[k]["status"] == "ok" and a[k][key] and b[k][key]]
        out[key] = {"max": max(diffs) if diffs else None, "mean": sum(diffs) / len(diffs) if diffs else None,
                    "pairs": len(diffs)}
    return out


def conclusions(screening: dict, alpha: float) -> dict:
    """What the screening concluded: kept factors; per response the factors significant at
    the campaign's ``alpha`` and the coded effects (coefficients)."""
    out = {"kept": screening.get("kept", [])}
    for resp in RESPONSES:
        fit = (screening.get("anova") or {}).get(resp) or {}
        out[resp] = {
            "significant": sorted(row["source"] for row in fit.get("anova", [])
                                  if row.get("p") is not None and row["source"] in fit.get("terms", [])
                                  and row["p"] < alpha),
            "coefficients": {k: v for k, v in fit.get("coefficients", {}).items() if k != "Intercept"},
        }
    return out


def compare_conclusions(a: dict, ref: dict) -> dict:
    """Same kept set and significant sets; largest coded-effect difference as a fraction
    of the reference's largest effect, per response."""
    out = {"same_kept": sorted(a["kept"]) == sorted(ref["kept"])}
    for resp in RESPONSES:
        ca, cr = a[resp]["coefficients"], ref[resp]["coefficients"]
        scale = max((abs(v) for v in cr.values()), default=0.0)
        out[resp] = {"same_significant": a[resp]["significant"] == ref[resp]["significant"],
                     "largest_effect_difference": (max(abs(ca[k] - cr[k]) for k in cr if k in ca) / scale)
                     if scale and ca else None}
    return out


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("--stage", default="screening", choices=["screening", "surface"])
    ap.add_argument("--configs", default=DEFAULT_CONFIGS,
                    help=f"comma-separated, from {', '.join(CONFIGS)} (default {DEFAULT_CONFIGS}); "
                         "comparisons are against study, else against fresh")
    ap.add_argument("--literal-cases", type=int, default=2,
                    help="with the literal configuration: how many of the design's runs to run in full (default 2)")
    ap.add_argument("--literal-jobs", type=int, default=1,
                    help="literal cases at a time (default 1, as the study)")
    ap.add_argument("--literal-runs", default=None, metavar="LIST",
                    help="which of the design's runs (comma-separated run numbers, first seed) to run in full "
                         "(default: the first --literal-cases)")
    ap.add_argument("--bracket", action="store_true",
                    help="with literal and fresh: run fresh before the first literal case and after each, and "
                         "take each literal case's ratio against the mean of the fresh runs either side of it "
                         "(the machine's speed drifts over a sitting)")
    ap.add_argument("--literal-json", type=Path,
                    help="a literal measurement printed by an earlier run: the speedups are taken against it")
    args = ap.parse_args()
    names = args.configs.split(",")
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown configuration(s) {', '.join(unknown)}: choose from {', '.join(CONFIGS)}")
    try:
        literal_runs = ([int(r) for r in args.literal_runs.split(",")] if args.literal_runs
                        else list(range(1, args.literal_cases + 1)))
    except ValueError:
        ap.error(f"--literal-runs must be comma-separated run numbers; got {args.literal_runs!r}")
    if args.bracket and not {"literal", "fresh"} <= set(names):
        ap.error("--bracket needs both literal and fresh in --configs")
    work = Path(tempfile.mkdtemp(prefix="asdem-protocol-"))
    literal = None
    bracket = None
    if args.bracket:
        names.remove("literal")
        names.remove("fresh")
        literal, bracket, fresh_first = run_bracketed(work, args.stage, literal_runs, args.literal_jobs)
    elif "literal" in names:
        names.remove("literal")
        literal = run_literal(work, args.stage, literal_runs, args.literal_jobs)
    elif args.literal_json:
        literal = json.loads(args.literal_json.read_text())["literal"]
    walls, rows, concl = {}, {}, {}
    if bracket:
        walls["fresh"], rows["fresh"], concl["fresh"] = fresh_first
        names.insert(0, "fresh")
    if not names:
        emit({"benchmark": "protocol", "design": args.stage, "literal": literal, "workdir": str(work)})
        return
    ref = "study" if "study" in names else "fresh"
    if ref not in names:
        ap.error("--configs must include study or fresh (the reference of the comparisons)")
    for name in names:
        if name not in walls:
            walls[name], rows[name], concl[name] = run(work, name, args.stage)
    result = {"benchmark": "protocol", "design": args.stage, "cases": len(rows[ref]), "reference": ref,
              "wall_s": walls,
              "not_ok": {n: sorted(f"{k[0]} run {k[1]}: {v['status']}" for k, v in r.items() if v["status"] != "ok")
                         for n, r in rows.items()},
              "configs": {n: {"speedup": walls[ref] / walls[n],
                              "index_rel_diff": rel_diff(rows[n], rows[ref]),
                              "screening_vs_reference": compare_conclusions(concl[n], concl[ref])}
                          for n in names if n != ref},
              "screening": concl, "workdir": str(work),
              "targets": {"speedup": ">= 20 (vs study)", "index_difference": "<= 0.02 (vs study)",
                          "speedup_vs_literal": ">= 100"}}
    if literal:
        # the literal fill is another realisation: no run-by-run comparison, only the cost
        result["literal"] = literal
        result["speedup_vs_literal"] = {n: literal["design_estimate_s"] / w for n, w in walls.items()}
    if bracket:
        result["bracket"] = bracket
    emit(result)


if __name__ == "__main__":
    main()
