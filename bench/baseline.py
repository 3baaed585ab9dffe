"""The calibration that verifies vs the hand-made baseline a user would otherwise write.

    python bench/baseline.py [CAMPAIGN] [--workdir runs/baseline] [--rounds]

Two whole calibrations of CAMPAIGN's design (default cases/demo-calibration.toml), one
after the other in one sitting, each from an empty store, all cores busy:

- ``asdem``: the campaign as shipped (k shared packing seeds, the seed a block, each
  optimum verified on fresh seeds).
- ``baseline``: the competent hand-made study: the same design on one packing seed, every
  case its own packing at asdem's auto steps (``reuse_packings = "none"``,
  ``replicates = 1``), verified the same way.

Both stop after round 0 (``[refine] max_rounds = 0``) so that they run the same design;
``--rounds`` keeps the campaign's refinement rounds (their number then depends on the
verdicts). For each: wall time, core seconds (cases and shared fills), runs per stage, the
screening's effects and their standard errors, the factors kept and the verdicts. Target
(issue 16): asdem's wall time <= 1.5x the baseline's. JSON on stdout.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import CASES, REPO, arg_parser, emit  # noqa: E402
from recovery import campaign_copy  # noqa: E402

from orchestrator.campaign import load_campaign  # noqa: E402
from orchestrator.casedir import read_run_record  # noqa: E402
from orchestrator.store import Store  # noqa: E402


def variant(campaign: Path, workdir: Path, name: str, rounds: bool) -> Path:
    """A copy of ``campaign`` in ``workdir`` (its store and runs there too): ``asdem`` as it
    is, ``baseline`` on one seed with a packing per case."""
    updates: dict = {"name": name}
    if name == "baseline":
        updates.update(reuse_packings="none", replicates=1)
    if not rounds:
        updates["refine"] = {"max_rounds": 0}
    drop = ("packing_soil", "seeds") if name == "baseline" else ()
    return campaign_copy(campaign, workdir / f"{name}.toml", updates, drop)


def calibrate(campaign: Path) -> tuple[float, float]:
    """Start (epoch s) and wall time of a whole ``asdem calibrate`` from an empty store."""
    loaded = load_campaign(campaign)
    if Path(loaded.store_path).exists():
        raise SystemExit(f"{loaded.store_path} exists: give an empty --workdir, the timing needs an empty store")
    epoch, start = time.time(), time.perf_counter()
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "calibrate", str(campaign), "--no-report"],
                   cwd=REPO, check=True, stdout=sys.stderr)  # asdem's tables: stdout is the JSON
    return epoch, time.perf_counter() - start


def summary(campaign: Path, epoch: float, wall: float) -> dict:
    loaded = load_campaign(campaign)
    ranks = loaded.campaign.executor.ranks_per_case
    with Store(loaded.store_path) as store:
        table = store.results_table()
        stages = {s["name"]: store.stage(s["name"]) for s in store.stages()}
    fills = 0.0
    packings = loaded.workdir / "packings"
    if packings.is_dir():
        for d in packings.iterdir():
            record = read_run_record(d)
            fills += record.wall_time * ranks if record is not None else 0.0
    cases = float(table["wall_time"].fillna(0).sum()) * ranks
    screening = (stages.get("screening") or {}).get("result") or {}
    verdicts = [{k: row[k] for k in ("optimum", "response", "simulated", "measured", "error_pct", "verdict")}
                for name, s in stages.items() if name.startswith("verify")
                for row in (s.get("result") or {}).get("table", [])]
    return {
        "campaign": str(campaign), "wall_s": wall,
        # when each stage was done, from the start (the store's finish times)
        "stage_done_s": {name: s["finished_at"] - epoch for name, s in stages.items() if s.get("finished_at")},
        "runs": {str(k): int(v) for k, v in table.groupby("stage").size().items()},
        "not_ok": int((table["status"] != "ok").sum()),
        "core_seconds_cases": cases, "core_seconds_shared_fills": fills, "core_seconds": cases + fills,
        "kept": screening.get("kept"),
        "screening": {r: {"effects": a["effects"], "effect_std_errors": a["effect_std_errors"],
                          "df_resid": a["df_resid"]} for r, a in (screening.get("anova") or {}).items()},
        "verdicts": verdicts,
    }


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("campaign", type=Path, nargs="?", default=CASES / "demo-calibration.toml")
    ap.add_argument("--workdir", type=Path, default=REPO / "runs" / "baseline")
    ap.add_argument("--rounds", action="store_true", help="keep the campaign's refinement rounds")
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    results = {}
    for name in ("baseline", "asdem"):
        path = variant(args.campaign, args.workdir, name, args.rounds)
        results[name] = summary(path, *calibrate(path))
    a, b = results["asdem"], results["baseline"]
    se_ratio = {r: {f: b["screening"][r]["effect_std_errors"][f] / se
                    for f, se in a["screening"][r]["effect_std_errors"].items() if se}
                for r in a["screening"] if r in b["screening"]}
    emit({"benchmark": "baseline", **results,
          "wall_ratio_asdem_over_baseline": a["wall_s"] / b["wall_s"],
          "core_ratio_asdem_over_baseline": a["core_seconds"] / b["core_seconds"],
          "screening_se_ratio_baseline_over_asdem": se_ratio,
          "target": "wall_ratio_asdem_over_baseline <= 1.5"})


if __name__ == "__main__":
    main()
