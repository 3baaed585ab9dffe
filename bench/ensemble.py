"""The ensemble test of a lever that changes the packing: two `asdem noise` studies of the
same case and seeds, the baseline and the lever, compared index by index.

    python bench/ensemble.py BASELINE LEVER [--index velocity_threshold ...] [--read-with indices.NAME=VALUE ...]

BASELINE and LEVER are each an `asdem noise --json` output, or a work directory whose
``cases/ID/`` hold finished cases of one case over packing seeds (an `asdem noise` study's,
the kept runs of bench/fillend.py's ``settled/`` or ``fixed/``, bench/rewave.py's): those are
read again from their records, no LIGGGHTS run, so that kept records judge a new lever
without being rerun. Every case of a directory is read alike: with today's index defaults and
the ``--read-with`` settings, not with the ``[indices]`` its case.json recorded (a bench's
``--lever indices...`` puts its reading there). A JSON result's values are as its study
read them. ``FILE:fixed`` or ``FILE:settled`` is one side of a bench/fillend.py or
bench/pool.py result, its summaries as recorded (the fixed fill of a study whose runs are
gone, say): it must have been read with the same index settings as the other study (read a
work directory alike with ``--read-with``), and it has no cost (another sitting's).

A lever that changes the realisation of the soil (fill or compression protocol, shared
packings, insertion) cannot be judged run by run; it passes when, for every index, over the
seeds (>= 8 each):

- the means differ by at most two standard errors of the difference, **and** by at most
  3 % of the baseline's mean;
- the lever's SD is at most 1.25 x the baseline's.

A lever that keeps the realisation (wave step, early stop, scheduling, or one that leaves
the soil as it was, such as a shorter hold of a soil at rest) is judged run by run instead:
on the seeds both studies ran, every index within 2 % of the baseline's. Both tests are
reported when the seeds match, and ``passed`` says which one the lever passed.

It also reports the cost: core seconds per run of each study (wall time x ranks) and
their ratio (meaningful only when both studies ran on an otherwise idle machine). A work
directory of bench/rewave.py's reruns has none: its wall times are the waves' alone. Prints
JSON.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import REPO, arg_parser, emit  # noqa: E402

from orchestrator import config as cfg  # noqa: E402
from orchestrator.casedir import read_case_json, read_run_record  # noqa: E402
from orchestrator.errors import ConfigError, OutputError  # noqa: E402
from orchestrator.evaluate import evaluate  # noqa: E402
from orchestrator.indices import IndexSettings  # noqa: E402
from orchestrator.models import RunRecord  # noqa: E402
from orchestrator.noise import index_values, noise_summary  # noqa: E402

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


def read_again(case_dir: Path, record: RunRecord, reading: dict | None = None) -> tuple[str, dict[str, float]]:
    """A finished case's status and index values, read again from its records (no LIGGGHTS
    run): with the index settings ``reading``, or the case's own when None."""
    record, indices = evaluate(case_dir, record, settings=reading)
    return record.status, index_values(indices, record.packing)


#: the reason bench/rewave.py records on a case whose waves it reran from another case's
#: packing: its wall time is the waves', not a whole run's
WAVES_RERUN = "finished (waves rerun from the source's packing)"


def ranks_of(meta: dict, case_json: Path) -> int:
    """The MPI ranks a finished case ran on, from its case.json: the rank count its run key
    was made for (``identity``), else, in a case.json without one, ``execution.np``. Another
    rank count splits the domain otherwise: another realisation of the soil."""
    identity, execution = meta.get("identity"), meta.get("execution")
    ranks = (identity.get("ranks") if isinstance(identity, dict) and "ranks" in identity
             else execution.get("np", 1) if isinstance(execution, dict) else None)
    if isinstance(ranks, bool) or not isinstance(ranks, int) or ranks < 1:
        raise OutputError(f"no rank count (identity.ranks or execution.np): {identity!r}, {execution!r}",
                          path=case_json)
    return ranks


def differing(a: dict, b: dict) -> list[str]:
    """The keys whose values differ between two mappings, sorted (pure)."""
    return sorted(k for k in {*a, *b} if a.get(k) != b.get(k))


def read_otherwise(first: str, a: dict, second: str, b: dict, changed: list[str]) -> str:
    """How two readings differ in the settings ``changed``: "FIRST was read with
    indices.K = A, SECOND with B" (pure)."""
    return (f"{first} was read with " + ", ".join(f"indices.{k} = {a.get(k)!r}" for k in changed)
            + f", {second} with " + ", ".join(repr(b.get(k)) for k in changed))


def study_of_case_dirs(workdir: Path, reading: dict | None = None) -> dict:
    """The finished cases under ``workdir/cases/`` as an `asdem noise --json` result, each read
    again with the index settings ``reading`` (unset ones at today's defaults; None: {}),
    whatever their case.json recorded. They must be one case over packing seeds: case files
    that differ in anything but ``particles.seed`` and their ``[indices]``, or two cases of
    one seed, or cases run on different rank counts, are refused."""
    reading = dict(reading or {})
    try:
        settings = IndexSettings.filled(reading)
    except ConfigError as exc:
        raise SystemExit(f"--read-with: {exc}") from None
    cases = workdir / "cases"
    if not cases.is_dir():
        raise SystemExit(f"{workdir}: no cases/ here: not a work directory of finished cases (cases/ID/)")
    runs, costs, case_of, name = [], [], None, None
    for d in sorted(cases.iterdir()):
        record = read_run_record(d)
        if record is None or not record.ok:
            continue
        try:
            meta = read_case_json(d)
            if not isinstance(meta.get("parameters"), dict):
                raise OutputError('no "parameters" object', path=d / "case.json")
            # through today's case model: a case.json written before a field was added reads it
            # at its default, so kept runs of one case from several sittings stay one case
            parameters = cfg.case_from_dict(cfg.trim_dump(meta["parameters"]),
                                            str(d / "case.json")).model_dump(mode="json")
            ranks = ranks_of(meta, d / "case.json")
        except (ConfigError, OutputError) as exc:
            raise SystemExit(f"{d}: {exc}") from None
        seed = int(parameters["particles"]["seed"])
        # the seed is what varies; the [indices] are a reading, and every case is read alike here.
        # The rank count is not among the parameters, and another is another realisation
        this_case = {**parameters, "particles": {**parameters["particles"], "seed": None}, "indices": None,
                     "ranks": ranks}
        if case_of is None:
            case_of, name = (d, this_case), meta.get("name")
        elif this_case != case_of[1]:
            differ = differing(this_case, case_of[1])
            raise SystemExit(f"{workdir}: {case_of[0].name} and {d.name} are different cases, not one case "
                             f"over packing seeds (they differ in {', '.join(differ)})")
        status, values = read_again(d, record, reading)
        runs.append({"seed": seed, "case_id": d.name, "status": status, "wall_time": record.wall_time,
                     "values": values})
        if status == "ok":
            costs.append(None if record.reason == WAVES_RERUN else record.wall_time * ranks)
    if not runs:
        raise SystemExit(f"{workdir}: no finished case under cases/")
    seeds = [r["seed"] for r in runs]
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        raise SystemExit(f"{workdir}: more than one finished case of seed {', '.join(map(str, twice))}")
    usable = [r["values"] for r in runs if r["status"] == "ok"]
    return {"case": name, "seeds": sorted(seeds), "workdir": str(workdir), "index_settings": settings, "runs": runs,
            "usable": len(usable),
            "core_seconds_per_run": sum(costs) / len(costs) if costs and None not in costs else None,
            "summary": noise_summary(usable)}


def reading_of(overrides: list[str]) -> dict:
    """``indices.NAME=VALUE`` options as index settings (the values parsed as --set parses them)."""
    bad = [o for o in overrides if not o.partition("=")[0].strip().startswith("indices.")]
    if bad:
        raise SystemExit(f"--read-with takes index settings, indices.NAME=VALUE; not {', '.join(bad)}")
    try:
        return cfg.apply_overrides({"indices": {}}, overrides)["indices"]
    except ConfigError as exc:
        raise SystemExit(str(exc)) from None


# bench/fillend.py results written before 2026-12-17 do not record the index settings
# their records were read with: these defaults of the time (docs/noise.md#index-estimators)
# under the case's own [indices], which they record in baseline_parameters
LEGACY_INDEX_DEFAULTS = {"detect_fraction": 0.05, "cycle_hysteresis": 0.0}


def seed_range(part: dict, name: str) -> range:
    try:
        return range(int(part["first_seed"]), int(part["first_seed"]) + int(part["seeds"]))
    except (KeyError, TypeError, ValueError):
        raise SystemExit(f"{name}: no first_seed and seeds: not a bench/fillend.py result") from None


def read_with(part: dict, which: str, name: str) -> dict:
    """The index settings (every one) that a part's side ``which``, "fixed" or "settled", was
    read with."""
    if "index_settings" in part:
        # a setting added since the part was written takes its default, which keeps the
        # reading of before (min_first_wave_margin, added 2026-12-17, only sets a flag)
        recorded = part["index_settings"][which]
    elif any(s.startswith("indices.") for s in [*part.get("set", []), *part.get("lever", [])]):
        raise SystemExit(f"{name}: it overrides index settings but does not record what its records "
                         "were read with (written before 2026-12-17): it cannot be compared")
    else:
        given = {k: v for k, v in ((part.get("baseline_parameters") or {}).get("indices") or {}).items()
                 if v is not None}
        recorded = {**LEGACY_INDEX_DEFAULTS, **given}
    try:
        return IndexSettings.filled(recorded)
    except ConfigError as exc:
        raise SystemExit(f"{name}: its {which} side's index settings: {exc}") from None


def side(test: dict, i: int, name: str, index: str) -> dict:
    """Side ``i`` (0: the baseline, 1: the lever) of a recorded ensemble test of one index:
    its n, mean and SD."""
    if "mean" not in test:
        raise SystemExit(f"{name}: {index} has no means ({test.get('verdict')}): nothing to pool")
    return {"n": test["n"][i], "mean": test["mean"][i], "sd": test["sd"][i]}


#: a bench/fillend.py or bench/pool.py result holds two studies: its baseline, the fixed
#: fill, and its lever, the settled end (in this order in each test's n, mean and SD)
RECORDED_SIDES = ("fixed", "settled")


def recorded_side(result: dict, which: str, name: str) -> dict:
    """Side ``which`` of a bench/fillend.py or bench/pool.py result as a study, in the
    shape ``compare`` reads (pure but for the refusals): each tested index's n, mean and
    SD, the seeds' values where the result kept them, its seeds, the index settings its
    records were read with. No cost per run: it ran in another sitting."""
    if result.get("benchmark") not in ("fillend", "pool"):
        raise SystemExit(f"{name}: benchmark = {result.get('benchmark')!r}: not a bench/fillend.py or "
                         "bench/pool.py result, whose sides are fixed and settled")
    if which not in RECORDED_SIDES:
        raise SystemExit(f"{name}: no side {which!r}; its sides are {' and '.join(RECORDED_SIDES)}")
    if result["benchmark"] == "pool" and "index_settings" not in result:
        # its parts may have been read with their cases' own [indices], which it did not keep
        raise SystemExit(f"{name}: a bench/pool.py result written before 2026-12-17 does not record "
                         "the index settings its parts were read with; pool its parts again")
    i = RECORDED_SIDES.index(which)
    parts = result.get("parts") if result["benchmark"] == "pool" else [result]
    seeds = sorted(s for part in parts or [] for s in seed_range(part, name))
    runs = (result.get("runs") or {}).get(which) or []
    return {"case": result.get("case"), "seeds": seeds, "recorded_in": name, "runs": runs,
            "index_settings": read_with(result, which, name),
            "summary": {index: side(test, i, name, index) for index, test in (result.get("tests") or {}).items()},
            "core_seconds_per_run": None}


def load_study(path: Path, reading: dict | None = None) -> dict:
    """An `asdem noise --json` file; ``FILE:fixed`` or ``FILE:settled``, a side of a
    bench/fillend.py or bench/pool.py result; or a work directory of finished cases read
    again with the index settings ``reading``."""
    if path.is_dir():
        return study_of_case_dirs(path, reading)
    file, colon, which = str(path).rpartition(":")
    if colon and not path.exists():
        path = Path(file)
    else:
        which = None
    if not path.exists():
        raise SystemExit(f"{path}: no such file or work directory")
    try:
        result = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not an `asdem noise --json` result ({exc})") from None
    if not isinstance(result, dict):
        raise SystemExit(f"{path}: not an `asdem noise --json` result (a JSON {type(result).__name__})")
    if which is not None:
        return recorded_side(result, which, str(path))
    if result.get("benchmark") in ("fillend", "pool"):
        raise SystemExit(f"{path}: a bench/{result['benchmark']}.py result holds two studies: name one, "
                         + " or ".join(f"{path}:{w}" for w in RECORDED_SIDES))
    return result


def check_read_alike(base: dict, lever: dict, names: tuple[str, str]) -> None:
    """Refuse two studies whose records were read with other index settings, where both
    say what they were read with: their indices are not the same numbers."""
    a, b = base.get("index_settings"), lever.get("index_settings")
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return   # an `asdem noise --json` result does not record its reading
    changed = differing(a, b)
    if not changed:
        return
    message = read_otherwise(names[0], a, names[1], b, changed) + ": their indices are not the same numbers"
    if ("recorded_in" in base) != ("recorded_in" in lever):
        # one is a recorded side, the other a work directory, which can be read again alike
        recorded = a if "recorded_in" in base else b
        message += ". Read the work directory alike: " + " ".join(
            f"--read-with indices.{k}={recorded.get(k)!r}" for k in changed)
    raise SystemExit(message)


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("baseline", type=Path, help="an `asdem noise --json` file, a work directory with cases/ID/, "
                                                "or FILE:fixed / FILE:settled of a bench/fillend.py or pool.py result")
    ap.add_argument("lever", type=Path, help="the same, for the lever")
    ap.add_argument("--index", action="append", default=None, metavar="NAME",
                    help="an index to judge, as `asdem noise --json` names it (repeatable; default: "
                         + ", ".join(DEFAULT_INDICES) + "), e.g. whole_record_frequency")
    ap.add_argument("--read-with", action="append", default=[], metavar="indices.NAME=VALUE",
                    help="an index setting to read work directories' records with (repeatable; the rest at "
                         "today's defaults), e.g. indices.detect_fraction=0.05")
    args = ap.parse_args()
    if args.read_with and not (args.baseline.is_dir() or args.lever.is_dir()):
        raise SystemExit("--read-with reads the records of work directories; both are JSON results, "
                         "whose values are as their studies read them")
    base, lever = (load_study(p, reading_of(args.read_with)) for p in (args.baseline, args.lever))
    check_read_alike(base, lever, (str(args.baseline), str(args.lever)))
    reported = sorted(set(base["summary"]) & set(lever["summary"]))
    unknown = [n for n in args.index or [] if n not in reported]
    if unknown:
        raise SystemExit(f"--index {', '.join(unknown)}: not an index both studies report; they report "
                         f"{', '.join(reported)}")
    if base["seeds"] != lever["seeds"]:
        print(f"warning: different seeds ({base['seeds']} vs {lever['seeds']})", file=sys.stderr)
    emit({"baseline": str(args.baseline), "lever": str(args.lever),
          # how each directory's records were read (None: a JSON result, read by its study)
          "index_settings": [base.get("index_settings"), lever.get("index_settings")],
          **compare(base, lever, args.index),
          # seed by seed, what both tests were computed from
          "runs": {"baseline": base.get("runs"), "lever": lever.get("runs")}})


if __name__ == "__main__":
    main()
