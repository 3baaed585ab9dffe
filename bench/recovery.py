"""Parameter recovery: does a calibration find a known soil back?

    python bench/recovery.py CAMPAIGN --soil NAME=VALUE [--soil ...] [--seeds 8]
        [--first-seed 200001] [--workdir runs/recovery] [--noise-workdir DIR] [--use-campaign-targets]

1. Simulates the campaign's base case at the known soil (``--soil``: case-file fields,
   e.g. ``soil.shear_modulus=2e9``) over ``--seeds`` fresh packing seeds (an ``asdem
   noise`` study in WORKDIR/noise; finished seeds are reused).
2. Takes each response's mean over those seeds as the measured target, with the mean's
   standard error as its sd, writes WORKDIR/recovery.toml (the campaign with these targets)
   and calibrates it (its store beside it; a rerun resumes). With
   ``--use-campaign-targets`` the campaign is calibrated as it is (its targets were made
   this way, as cases/demo-calibration.toml's were), and the seeds' means are reported
   beside its targets.
3. Reports, per factor kept by the screening: the known value, the calibrated one, their
   distance in % of the factor's range, the band of values consistent with the targets
   and whether the known value lies inside it; and the verdict of the final optimum.

Factors the screening fixed are reported with their fixed value against the known one
(a known soil off the fixed level is a model discrepancy the kept factors must absorb).
Prints JSON. Heavy: a noise study plus a whole calibration (the demo: ~10 + ~25 min on 2
cores).
"""

from __future__ import annotations

import math
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import REPO, arg_parser, emit  # noqa: E402

from orchestrator import calibrate as pipeline  # noqa: E402
from orchestrator import config as cfg  # noqa: E402
from orchestrator.campaign import load_campaign  # noqa: E402
from orchestrator.noise import summarize  # noqa: E402
from orchestrator.store import Store  # noqa: E402


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} as TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").isalnum() else toml_value(k)


def dump_toml(data: dict) -> str:
    """A campaign dict as TOML (top-level values, then tables, then arrays of tables)."""
    lines = [f"{_key(k)} = {toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))
             or k == "responses"]
    for k, v in data.items():
        if isinstance(v, dict) and k != "responses":
            lines += ["", f"[{k}]"] + [f"{_key(a)} = {toml_value(b)}" for a, b in v.items()]
    for k, v in data.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{_key(a)} = {toml_value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"


def campaign_copy(campaign: Path, path: Path, updates: dict, drop: tuple[str, ...] = ()) -> Path:
    """Write a copy of ``campaign`` to ``path``: its top-level ``updates`` applied, the
    ``drop`` keys removed, and its base case made absolute (the copy lives elsewhere)."""
    data = tomllib.loads(campaign.read_text())
    base = Path(data["base_case"])
    data["base_case"] = str(base if base.is_absolute() else (campaign.parent / base).resolve())
    for key in drop:
        data.pop(key, None)
    for key, value in updates.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dump_toml(data))
    return path


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("campaign", type=Path)
    ap.add_argument("--soil", action="append", default=[], metavar="NAME=VALUE", required=True)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=200_001)
    ap.add_argument("--workdir", type=Path, default=REPO / "runs" / "recovery")
    ap.add_argument("--noise-workdir", type=Path, default=None,
                    help="where the known soil's seeds live (default WORKDIR/noise; an earlier asdem noise study "
                         "of the same case and seeds is reused)")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--use-campaign-targets", action="store_true")
    args = ap.parse_args()

    loaded = load_campaign(args.campaign)
    c = loaded.campaign
    known_soil = cfg.apply_overrides(cfg.trim_dump(loaded.base_case.model_dump(mode="json")), args.soil)
    case = cfg.case_from_dict(known_soil, "known soil")
    base = loaded.base_case.model_dump(mode="json")
    # the known values as the validated case holds them
    truth = case.model_dump(mode="json")
    known = {}
    for item in args.soil:
        section, field = item.partition("=")[0].strip().split(".", 1)
        known[f"{section}.{field}"] = truth[section][field]

    # 1. the known soil over fresh seeds
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    noise_dir = args.noise_workdir or args.workdir / "noise"
    options = pipeline.RunOptions(jobs=args.jobs, live_progress=False)
    study = pipeline.noise_study(case, seeds, noise_dir, options)
    with Store(noise_dir / "noise.sqlite") as store:
        rows = store.results([r["case_id"] for r in study["runs"]])
    simulated = {}
    for r in c.responses:
        values = [float(row.indices[r]) for row in rows.values() if row.ok and row.indices
                  and row.indices.get(r) is not None and math.isfinite(float(row.indices[r]))]
        s = summarize(values)
        simulated[r] = {"mean": s["mean"], "sd": s["sd"], "n": s["n"],
                        "se": s["sd"] / math.sqrt(s["n"]) if s["n"] > 1 else None}

    # 2. calibrate against them
    if args.use_campaign_targets:
        path = args.campaign
    else:
        responses = {r: {"value": round(v["mean"], 6), "sd": round(v["se"] or 0.0, 6)} for r, v in simulated.items()}
        path = campaign_copy(args.campaign, args.workdir / "recovery.toml", {"name": "recovery", "responses": responses},
                             drop=("response_sd",))
    target_campaign = load_campaign(path)
    result = pipeline.calibrate(target_campaign, pipeline.RunOptions(jobs=args.jobs, live_progress=False))

    # 3. known vs found
    verdict = result.get("verdict") or {}
    found = verdict.get("parameters") or {}
    bands = {b["name"]: b for b in (result.get("optimize") or {}).get("bands", {}).get("factors", [])}
    fixed = result["screening"]["fixed"]
    factors = []
    for spec in c.factors:
        section, field = spec.name.split(".", 1)
        truth = known.get(spec.name, base[section][field])
        entry = {"name": spec.name, "known": truth, "range": [spec.low, spec.high]}
        if spec.name in found:
            entry["calibrated"] = found[spec.name]
            entry["distance_pct_of_range"] = abs(found[spec.name] - truth) / (spec.high - spec.low) * 100
            b = bands.get(spec.name)
            if b and b["band_low"] is not None:
                entry["band"] = [b["band_low"], b["band_high"]]
                entry["known_inside_band"] = b["band_low"] <= truth <= b["band_high"]
                entry["identified"] = not b["unidentified"]
        else:
            entry["fixed_at"] = fixed.get(spec.name)
        factors.append(entry)
    emit({"campaign": str(path), "known_soil": known, "seeds": seeds, "simulated_at_known_soil": simulated,
          "targets": dict(target_campaign.campaign.responses), "target_sd": dict(target_campaign.campaign.response_sd),
          "kept": result["screening"]["kept"], "factors": factors,
          "verdict": {"passed": verdict.get("passed"), "round": verdict.get("round"),
                      "rows": [{k: row.get(k) for k in ("response", "simulated", "ci_low", "ci_high", "measured",
                                                        "error_pct", "tolerance_pct", "verdict", "target_in_ci")}
                               for row in verdict.get("rows", [])]},
          "core_seconds_per_noise_run": study["core_seconds_per_run"]})


if __name__ == "__main__":
    main()
