"""Benchmark: asdem's levers vs the study's protocol, on the demo calibration's design.

Three configurations of the same design, run one after another in one sitting:

- ``study``: every case fills, settles and compresses its own packing, then runs both
  wave runs at a fixed 1e-8 s step for the full record, one case after another (jobs=1).
- ``levers``: shared packings, the "auto" wave step, early stop, the local pool on all
  cores (the demo's defaults).
- ``fresh``: the levers but every case packs its own (isolates the effect of packing
  reuse on the indices: ``levers`` vs ``fresh``).
- ``compressed`` (on request): the levers, sharing the compressed packing instead of the
  settled fill.

Reports the wall-time ratio study / levers (target >= 20x) and the largest relative
difference of each index between the configurations (target <= 2 % study vs levers).
The full protocol on the whole calibration takes hours here, so by default this runs the
screening design (12 runs); --stage surface adds the Box-Behnken.

Run: python bench/protocol.py [--stage screening|surface] [--configs levers,fresh,study]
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

CONFIGS = {
    "study": {"reuse": "none", "jobs": 1,
              "set": ["protocol.wave_time_step=1e-8", "protocol.early_stop=false"]},
    "levers": {"reuse": "fill", "jobs": None, "set": []},
    "compressed": {"reuse": "compressed", "jobs": None, "set": []},
    "fresh": {"reuse": "none", "jobs": None, "set": []},
}


def campaign_file(work: Path, name: str, reuse: str, jobs: int | None) -> Path:
    text = (CASES / "demo-calibration.toml").read_text()
    text = text.replace('base_case = "demo.toml"', f'base_case = "{CASES / "demo.toml"}"')
    text = re.sub(r"^reuse_packings = .*$", f'reuse_packings = "{reuse}"', text, flags=re.M)
    if jobs:
        text = text.replace('kind = "local"', f'kind = "local"\njobs = {jobs}')
    path = work / name / "campaign.toml"
    path.parent.mkdir(parents=True)
    path.write_text(text)
    return path


def run(work: Path, name: str, stage: str) -> tuple[float, dict]:
    conf = CONFIGS[name]
    loaded = load_campaign(campaign_file(work, name, conf["reuse"], conf["jobs"]), conf["set"])
    start = time.perf_counter()
    # flagged or failed runs are counted, not fatal: the comparison is over the pairs both have
    pipeline.calibrate(loaded, pipeline.RunOptions(until=stage, live_progress=False, drop_failed=True),
                       console=Console(stderr=True))
    wall = time.perf_counter() - start
    with Store(loaded.store_path) as store:
        table = store.results_table()
    rows = {(r.stage, r.run, r.replicate): {"velocity": r.velocity, "dominant_frequency": r.dominant_frequency,
                                             "plate_stress": r.plate_stress, "status": r.status}
            for r in table.itertuples()}
    return wall, rows


def max_rel_diff(a: dict, b: dict) -> dict:
    out = {}
    for key in ("velocity", "dominant_frequency", "plate_stress"):
        diffs = [abs(a[k][key] - b[k][key]) / abs(b[k][key]) for k in a
                 if k in b and a[k]["status"] == b[k]["status"] == "ok" and a[k][key] and b[k][key]]
        out[key] = {"max": max(diffs) if diffs else None, "mean": sum(diffs) / len(diffs) if diffs else None,
                    "pairs": len(diffs)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", default="screening", choices=["screening", "surface"])
    ap.add_argument("--configs", default="levers,fresh,study",
                    help=f"comma-separated, from {', '.join(CONFIGS)} (levers and fresh are needed)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="asdem-protocol-"))
    names = args.configs.split(",")
    walls, rows = {}, {}
    for name in names:
        walls[name], rows[name] = run(work, name, args.stage)
    not_ok = {n: sorted(f"run {k[1]}: {v['status']}" for k, v in r.items() if v["status"] != "ok") for n, r in rows.items()}
    result = {"benchmark": "protocol", "design": args.stage, "wall_s": walls, "cases": len(rows["levers"]),
              "not_ok": not_ok,
              "reuse_vs_fresh_rel_diff": max_rel_diff(rows["levers"], rows["fresh"]),
              "workdir": str(work)}
    if "compressed" in walls:
        result["compressed_vs_fresh_rel_diff"] = max_rel_diff(rows["compressed"], rows["fresh"])
    if "study" in walls:
        result["speedup_study_over_levers"] = walls["study"] / walls["levers"]
        result["levers_vs_study_rel_diff"] = max_rel_diff(rows["levers"], rows["study"])
        result["fresh_vs_study_rel_diff"] = max_rel_diff(rows["fresh"], rows["study"])
        result["targets"] = {"speedup": ">= 20", "index_difference": "<= 0.02"}
    emit(result)


if __name__ == "__main__":
    main()
