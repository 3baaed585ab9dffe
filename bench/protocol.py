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

For each configuration: wall time and speedup over ``study`` (target >= 20x), mean and
largest relative difference of each index against ``study`` run by run (target <= 2 %),
and the screening's conclusions (factors significant per response, factors kept, coded
effects) against the study's. The study protocol on the whole calibration would take
hours here, so by default this runs the screening design (12 runs); --stage surface adds
the Box-Behnken.

Run: python bench/protocol.py [--stage screening|surface] [--configs study,fresh,fill,...]
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

from _common import CASES, emit
from rich.console import Console

from orchestrator import calibrate as pipeline
from orchestrator.campaign import load_campaign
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
    path = work / name / "campaign.toml"
    path.parent.mkdir(parents=True)
    path.write_text(text)
    return path


def run(work: Path, name: str, stage: str) -> tuple[float, dict, dict]:
    """Wall time, index rows by (stage, run) and the screening's conclusions of one configuration."""
    conf = CONFIGS[name]
    loaded = load_campaign(campaign_file(work, name, conf), conf.get("set", []))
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
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default="screening", choices=["screening", "surface"])
    ap.add_argument("--configs", default=DEFAULT_CONFIGS,
                    help=f"comma-separated, from {', '.join(CONFIGS)} (default {DEFAULT_CONFIGS}); "
                         "comparisons are against study, else against fresh")
    args = ap.parse_args()
    names = args.configs.split(",")
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown configuration(s) {', '.join(unknown)}: choose from {', '.join(CONFIGS)}")
    ref = "study" if "study" in names else "fresh"
    if ref not in names:
        ap.error("--configs must include study or fresh (the reference of the comparisons)")
    work = Path(tempfile.mkdtemp(prefix="asdem-protocol-"))
    walls, rows, concl = {}, {}, {}
    for name in names:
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
              "targets": {"speedup": ">= 20 (vs study)", "index_difference": "<= 0.02 (vs study)"}}
    emit(result)


if __name__ == "__main__":
    main()
