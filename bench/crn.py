"""Common random numbers vs independent packings: the screening effects' standard errors
at equal core time.

    python bench/crn.py [CAMPAIGN] [--independent-replicates 1] [--workdir runs/crn]

CAMPAIGN (default cases/demo-calibration.toml) runs its screening as it is: with
``replicates = k``, ``reuse_packings = "fill"`` and ``packing_soil = []`` every design
point shares the k seeds' fills and the seed is a block. A copy with ``reuse_packings =
"none"`` and ``--independent-replicates`` replicates (every run its own fill, seeds 1..)
runs the same screening design. Both run through ``asdem calibrate --until screening``
(a finished store is reused: the campaign's own store, and WORKDIR/independent.sqlite).

Cost = core seconds: the cases' wall times times their ranks, plus the shared fills'.
For each response and factor it prints the effect and its standard error under both, and
the standard error scaled to equal core time, ``SE x sqrt(cost / cost of the shared
design)`` (a standard error falls as one over the square root of the runs). JSON.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import CASES, REPO, arg_parser, emit  # noqa: E402
from recovery import campaign_copy  # noqa: E402

from orchestrator.campaign import load_campaign  # noqa: E402
from orchestrator.casedir import read_run_record  # noqa: E402
from orchestrator.store import Store  # noqa: E402


def screening(campaign: Path) -> None:
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "calibrate", str(campaign), "--until", "screening",
                    "--no-report"], cwd=REPO, check=True, stdout=sys.stderr)  # stdout is the JSON


def _packing_seed(directory: Path) -> int | None:
    try:
        return int(json.loads((directory / "case.json").read_text())["parameters"]["particles"]["seed"])
    except (OSError, KeyError, ValueError, TypeError):
        return None


def cost_and_effects(campaign: Path) -> dict:
    loaded = load_campaign(campaign)
    ranks = loaded.campaign.executor.ranks_per_case
    with Store(loaded.store_path) as store:
        table = store.results_table("screening")
        result = store.stage("screening")["result"]
    cases = float(table["wall_time"].fillna(0).sum()) * ranks
    fills = 0.0
    packings = loaded.workdir / "packings"
    seeds = set(int(x) for x in table["seed"])
    if packings.is_dir():
        for d in packings.iterdir():
            record = read_run_record(d)
            # only the fills of the screening's seeds (later stages add their own)
            if record is not None and _packing_seed(d) in seeds:
                fills += record.wall_time * ranks
    effects = {r: {"effects": a["effects"], "effect_std_errors": a["effect_std_errors"], "df_resid": a["df_resid"],
                   "residual_sd": a["std_dev"], "block": a.get("block") is not None}
               for r, a in result["anova"].items()}
    return {"campaign": str(campaign), "runs": int(len(table)), "ok": int((table["status"] == "ok").sum()),
            "core_seconds_cases": cases, "core_seconds_shared_fills": fills, "core_seconds": cases + fills,
            "kept": result["kept"], "responses": effects}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("campaign", type=Path, nargs="?", default=CASES / "demo-calibration.toml")
    ap.add_argument("--independent-replicates", type=int, default=1)
    ap.add_argument("--workdir", type=Path, default=REPO / "runs" / "crn")
    args = ap.parse_args()

    screening(args.campaign)
    shared = cost_and_effects(args.campaign)

    copy = campaign_copy(args.campaign, args.workdir / "independent.toml",
                         {"name": "independent", "reuse_packings": "none", "replicates": args.independent_replicates},
                         drop=("packing_soil", "seeds"))
    screening(copy)
    independent = cost_and_effects(copy)

    compare = {}
    for r, s in shared["responses"].items():
        i = independent["responses"][r]
        rows = {}
        for name, se_s in s["effect_std_errors"].items():
            se_i = i["effect_std_errors"].get(name)
            scaled = se_i * math.sqrt(independent["core_seconds"] / shared["core_seconds"]) \
                if se_i is not None and math.isfinite(se_i) else None
            rows[name] = {"effect_shared": s["effects"][name], "se_shared": se_s,
                          "effect_independent": i["effects"].get(name), "se_independent": se_i,
                          "se_independent_at_shared_cost": scaled,
                          "ratio_at_equal_cost": scaled / se_s if scaled is not None and se_s else None}
        compare[r] = rows
    emit({"shared": shared, "independent": independent,
          "cost_ratio_independent_over_shared": independent["core_seconds"] / shared["core_seconds"],
          "effects": compare,
          "note": "se_independent_at_shared_cost = se_independent x sqrt(cost_independent / cost_shared); "
                  "ratio > 1: the shared seeds estimate the effects more precisely for the same core time"})


if __name__ == "__main__":
    main()
