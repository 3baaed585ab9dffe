"""Join the ensemble tests of one lever run in parts on disjoint seeds.

    python bench/pool.py PART.json PART.json [...]

Each PART.json is the output of `bench/fillend.py` for the same case, overrides, lever and
index settings, on its own seeds (``--first-seed``, ``--seeds``): seeds 1-4 in
one sitting and 5-8 in another, say, when the first sitting's runs are gone. The pooled
n, mean and SD of every index on each side are computed from the parts' own n, mean and
SD (bench/ensemble.py ``pool_summaries``: exactly what the eight runs' values would
give), and the ensemble test is run again on them. The run-by-run test pools exactly too
(its worst seed is the worst of the parts'). Fill steps pool as counts. Timings do not:
each part's core seconds and cost ratio are reported as measured in its own sitting.
JSON on stdout.

``recorded_baseline`` is the same pooling of the baseline side alone, which
`bench/fillend.py --baseline-json` judges a new lever against.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import arg_parser, emit  # noqa: E402
from ensemble import (RUN_BY_RUN_PCT, differing, ensemble_test, pool_summaries, read_otherwise,  # noqa: E402
                      read_with, recorded_side, seed_range, side)


# what must be the same in every part for the parts to be one study (and the index
# settings its records were read with: read_with)
SAME = ("benchmark", "case", "set", "lever")


def identity(part: dict, key: str):
    """What a part's ``key`` says about its runs: for "set" and "lever", the overrides but
    the index settings, which change only how the runs are read (read_with checks those)."""
    value = part.get(key)
    if key in ("set", "lever") and value is not None:
        return [o for o in value if not o.startswith("indices.")]
    return value


def check_parts(parts: dict[str, dict]) -> None:
    """Refuse parts that are not one lever on disjoint seeds, naming the file and field."""
    (first_name, first), *rest = parts.items()
    for name, part in rest:
        for key in SAME:
            if identity(part, key) != identity(first, key):
                raise SystemExit(f"{name}: {key} = {part.get(key)!r}, but {first_name} has {first.get(key)!r}")
        for which in ("fixed", "settled"):
            theirs, ours = read_with(first, which, first_name), read_with(part, which, name)
            if changed := differing(theirs, ours):
                raise SystemExit(read_otherwise(f"{name}: its {which} side", ours, f"{first_name}'s", theirs, changed)
                                 + ": their indices are not the same numbers")
    check_disjoint_seeds(parts)


def check_disjoint_seeds(parts: dict[str, dict]) -> None:
    seen: dict[int, str] = {}
    for name, part in parts.items():
        for seed in seed_range(part, name):
            if seed in seen:
                raise SystemExit(f"{name}: seed {seed} is also in {seen[seed]}; the parts must not share seeds")
            seen[seed] = name


def pool(parts: dict[str, dict]) -> dict:
    """The pooled tests of the parts (pure but for the refusals)."""
    first = next(iter(parts.values()))
    tests, run_by_run = {}, {}
    for index in first["tests"]:
        per_part = [(name, p["tests"].get(index)) for name, p in parts.items()]
        missing = [name for name, t in per_part if t is None]
        if missing:
            raise SystemExit(f"{missing[0]}: no test of {index}")
        tests[index] = ensemble_test(pool_summaries([side(t, 0, n, index) for n, t in per_part]),
                                     pool_summaries([side(t, 1, n, index) for n, t in per_part]))
        rbr = [p["run_by_run"][index] for p in parts.values() if p.get("run_by_run", {}).get(index, {}).get("seeds")]
        if rbr:
            worst = max(r["largest_pct"] for r in rbr)
            run_by_run[index] = {"seeds": sum(r["seeds"] for r in rbr), "largest_pct": worst,
                                 "verdict": "pass" if worst <= RUN_BY_RUN_PCT else "fail"}
        else:
            run_by_run[index] = {"seeds": 0, "verdict": "no common seeds"}
    ensemble_pass = all(t["verdict"] == "pass" for t in tests.values())
    run_by_run_pass = all(t["verdict"] == "pass" for t in run_by_run.values())
    out = {"tests": tests, "run_by_run": run_by_run, "verdict": "pass" if ensemble_pass else "fail",
           "passed": [n for n, ok in (("run by run", run_by_run_pass), ("ensemble", ensemble_pass)) if ok] or ["none"]}
    if all("fill_steps" in p for p in parts.values()):
        out["fill_steps"] = {k: pool_counts([p["fill_steps"][k] for p in parts.values()])
                             for k in first["fill_steps"]}
        f = out["fill_steps"]
        if f.get("fixed", {}).get("n") and f.get("settled", {}).get("n"):
            out["fill_steps_saved"] = 1 - f["settled"]["mean"] / f["fixed"]["mean"]
    # timings do not pool: parts run in other sittings, maybe on other machines (one
    # machine here ran the same decks 1.65-1.95x slower than another); each part's ratio holds
    out["cost_by_part"] = {name: {"core_seconds_per_run": p.get("core_seconds_per_run"),
                                  "cost_ratio": p.get("cost_ratio"), "machine": p.get("machine")}
                           for name, p in parts.items()}
    return out


def recorded_baseline(parts: dict[str, dict], case: str, sets: list[str], seeds: range,
                      parameters: dict | None = None, index_settings: dict | None = None) -> dict:
    """The baseline (fixed-fill) side of earlier bench/fillend.py results, pooled, in the
    shape of an `asdem noise` result as far as ensemble.compare reads it: each index's
    n, mean and SD, the seeds' own values where the part kept them, the fill steps (no
    timings: they were measured in other sittings), the index settings it was read with.
    The parts must be of ``case``, of the fixed-fill case ``parameters`` where a part recorded
    them (else, as earlier parts did not, with the same overrides ``sets``), read with the new
    lever's ``index_settings``, and together cover exactly ``seeds``, so that a new lever
    is judged on the seeds, the case and the reading the baseline ran (without
    ``index_settings``, the parts must agree with the first)."""
    first_name, first = next(iter(parts.items()))
    reading = index_settings if index_settings is not None else read_with(first, "fixed", first_name)
    against = "this study" if index_settings is not None else first_name
    for name, part in parts.items():
        if part.get("benchmark") != "fillend":
            raise SystemExit(f"{name}: benchmark = {part.get('benchmark')!r}: not a bench/fillend.py result")
        if part.get("case") != case:
            raise SystemExit(f"{name}: case = {part.get('case')!r}, but this study's is {case!r}")
        recorded = part.get("baseline_parameters")
        # where the part recorded its baseline's parameters, those are compared in full below;
        # the overrides that led to them may differ (a case file changed since, put back by --set)
        if (recorded is None or parameters is None) and identity(part, "set") != identity({"set": sets}, "set"):
            raise SystemExit(f"{name}: set = {part.get('set')!r}, but this study's is {sets!r}")
        if recorded is None:
            print(f"warning: {name} does not record its baseline's case parameters; "
                  f"that it is the same case as {case} is not checked", file=sys.stderr)
        # the case's [indices] is how its runs were read: compared in full below
        elif parameters is not None and (changed := differing({**recorded, "indices": None},
                                                                {**parameters, "indices": None})):
            raise SystemExit(f"{name}: its baseline is another case than {case} today (it differs in "
                             f"{', '.join(changed)})")
        theirs = read_with(part, "fixed", name)
        if changed := differing(theirs, reading):
            raise SystemExit(
                read_otherwise(f"{name}: its baseline", theirs, against, reading, changed)
                + ": the indices would not compare. Read the lever alike ("
                + " ".join(f"--lever indices.{k}={theirs.get(k)!r}" for k in changed)
                + ") or run the baseline again")
    check_disjoint_seeds(parts)
    covered = sorted(s for name, p in parts.items() for s in seed_range(p, name))
    if covered != list(seeds):
        raise SystemExit(f"the recorded baseline covers seeds {covered[0]}-{covered[-1]} ({len(covered)}), "
                         f"this study seeds {seeds.start}-{seeds.stop - 1} ({len(seeds)}): they must be the same")
    sides = [recorded_side(p, "fixed", name) for name, p in parts.items()]
    summary = {index: pool_summaries([s["summary"][index] for s in sides]) for index in first["tests"]}
    runs = [run for s in sides for run in s["runs"]]
    # no core seconds: the recorded runs' sittings are not this one, so no cost ratio
    return {"summary": summary, "runs": runs, "recorded_in": list(parts),
            "index_settings": reading,
            "fill_steps": pool_counts([p["fill_steps"]["fixed"] for p in parts.values()]),
            "core_seconds_per_run": None}


def read_parts(paths: list[Path]) -> dict[str, dict]:
    parts = {}
    for path in paths:
        try:
            parts[str(path)] = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise SystemExit(f"{path}: cannot read it as JSON ({exc})") from None
    return parts


def pool_counts(parts: list[dict]) -> dict:
    parts = [p for p in parts if p.get("n")]
    if not parts:
        return {}
    n = sum(p["n"] for p in parts)
    return {"mean": sum(p["mean"] * p["n"] for p in parts) / n, "min": min(p["min"] for p in parts),
            "max": max(p["max"] for p in parts), "n": n}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("parts", type=Path, nargs="+")
    args = ap.parse_args()
    if len(args.parts) < 2:
        ap.error("give at least two parts to pool")
    parts = read_parts(args.parts)
    check_parts(parts)
    first_name, first = next(iter(parts.items()))
    emit({"benchmark": "pool", "pooled": first["benchmark"], "case": first["case"], "set": first["set"],
          "lever": first["lever"], "parts": [{"path": name, "first_seed": p["first_seed"], "seeds": p["seeds"]}
                                             for name, p in parts.items()],
          "index_settings": {s: read_with(first, s, first_name) for s in ("fixed", "settled")},
          "seeds": sum(p["seeds"] for p in parts.values()), **pool(parts)})


if __name__ == "__main__":
    main()
