"""Benchmark: the end of the fill, a fixed duration vs the state of the soil.

    python bench/fillend.py [--case cases/demo.toml] [--settled-speed 0.05] [--seeds 16]
        [--first-seed 200001] [--set NAME=VALUE ...] [--lever NAME=VALUE ...]
        [--baseline-workdir DIR | --baseline-json JSON ...] [--workdir runs/fillend] [--interleave K]

Two `asdem noise` studies of the same case on the same packing seeds: the fill at its fixed
``protocol.fill_duration`` (the baseline) and the fill that ends at the first check where
the particles' RMS speed is below ``--settled-speed`` (``protocol.settled_speed``; the
duration stays the upper bound). ``--lever`` adds further overrides to the lever's study
only (an insertion lower in the box, say: ``--lever box.fill_height_fraction=0.6 --lever
particles.count=5070``); ``--set`` applies to both.

The settled fill stops the same trajectory earlier, at a soil that still moves a little,
so it is another realisation of the packing, and it is judged as an ensemble
(bench/ensemble.py: means within 2 SE and 3 %, SD not inflated by more than 25 %, over
>= 8 seeds); the run-by-run figures are reported beside it. The cost: fill steps per run
(from each run's packing report: they do not depend on the machine's load) and core
seconds per run (meaningful only on an idle machine). A baseline study already run (same
case, seeds and overrides, e.g. by `asdem noise`) is reused with ``--baseline-workdir``;
one recorded only in this benchmark's JSON (its runs gone with the machine they ran on),
with ``--baseline-json`` (one or more parts on disjoint seeds, pooled: bench/pool.py),
which must have been read with the lever's index settings (both sides' are recorded: a
first-wave frequency read with another detection level is another number).
A case that ships a settled end (cases/study-bench.toml) gets its fixed baseline from a
copy without its ``settled_speed`` line, written beside the baseline's study. JSON on stdout,
with each seed's values (to pool it with a part on other seeds: bench/pool.py).
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import CASES, REPO, arg_parser, emit  # noqa: E402
from ensemble import compare, noise_study  # noqa: E402
from pool import read_parts, recorded_baseline  # noqa: E402

from orchestrator import config as cfg  # noqa: E402
from orchestrator.config import load_case  # noqa: E402
from orchestrator.errors import AsdemError  # noqa: E402


def fill_steps(study: dict, fixed: int) -> list[int]:
    """Each finished run's fill steps, from its packing report (run.json): a settled fill
    reports where it ended; a fixed one runs its ``fixed`` steps."""
    out = []
    for run in study["runs"]:
        path = Path(study["workdir"]) / "cases" / run["case_id"] / "run.json"
        try:
            steps = json.loads(path.read_text())["packing"].get("fill_steps")
        except (OSError, KeyError, ValueError):
            continue
        out.append(int(steps) if steps is not None else fixed)
    return out


def without_settled_end(case):
    """The same case with the fill at its fixed duration (the baseline)."""
    return case.model_copy(update={"protocol": case.protocol.model_copy(update={"settled_speed": None})})


def fixed_fill_case(case_path: Path, workdir: Path) -> Path:
    """The case itself if its fill runs the fixed duration; else a copy of the case file
    without its ``settled_speed`` line (TOML has no null to --set it away), checked to be
    the same case but for that field."""
    case = load_case(case_path)
    if case.protocol.settled_speed is None:
        return case_path
    lines = case_path.read_text().splitlines(keepends=True)
    hits = [i for i, line in enumerate(lines) if re.match(r"\s*settled_speed\s*=", line)]
    if len(hits) != 1:
        raise SystemExit(f"{case_path}: expected one 'settled_speed = ...' line to remove for the "
                         f"fixed-fill baseline, found {len(hits)}")
    out = workdir / f"{case_path.stem}-fixed-fill.toml"
    out.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(line for i, line in enumerate(lines) if i != hits[0])
    if not out.exists() or out.read_text() != text:  # rewriting it would look like a new case
        out.write_text(text)
    if load_case(out).model_dump() != without_settled_end(case).model_dump():
        raise SystemExit(f"{out}: differs from {case_path} in more than settled_speed")
    return out


def seed_values(study: dict) -> list[dict]:
    return [{k: run.get(k) for k in ("seed", "status", "wall_time", "values")} for run in study["runs"]]


def steps_summary(steps: list[int]) -> dict:
    return {"mean": statistics.fmean(steps), "min": min(steps), "max": max(steps), "n": len(steps)} if steps else {}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("--case", type=Path, default=CASES / "demo.toml")
    ap.add_argument("--settled-speed", type=float, default=0.05, help="m/s (protocol.settled_speed of the lever)")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--first-seed", type=int, default=200_001)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                    help="case override for both studies")
    ap.add_argument("--lever", action="append", default=[], metavar="NAME=VALUE",
                    help="further case override for the lever's study only")
    ap.add_argument("--baseline-workdir", type=Path, default=None)
    ap.add_argument("--baseline-json", type=Path, action="append", default=[], metavar="JSON",
                    help="the fixed-fill baseline as recorded by earlier runs of this benchmark (same "
                         "case and --set; together the lever's seeds), pooled; its runs are not needed")
    ap.add_argument("--workdir", type=Path, default=REPO / "runs" / "fillend")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--interleave", type=int, default=None, metavar="K",
                    help="advance both studies K seeds at a time, the lever first, so that a stop "
                         "(both resume seed by seed) leaves them with the same seeds")
    args = ap.parse_args()
    if args.seeds < 2:
        ap.error(f"--seeds must be >= 2 (an SD needs two seeds; `asdem noise` refuses fewer); got {args.seeds}")
    if args.interleave is not None and args.interleave < 2:
        # each step is an `asdem noise --seeds K`, and a noise study needs two seeds
        ap.error(f"--interleave must be >= 2 (each step runs a noise study of K seeds, and "
                 f"`asdem noise` refuses fewer than 2); got {args.interleave}")

    if args.baseline_json and args.baseline_workdir:
        ap.error("--baseline-json and --baseline-workdir are two ways to give the baseline: give one")
    lever_sets = [*args.sets, f"protocol.settled_speed={args.settled_speed!r}", *args.lever]
    try:
        case, lever_case = load_case(args.case, args.sets), load_case(args.case, lever_sets)
    except AsdemError as exc:
        ap.error(str(exc))
    baseline_parameters = without_settled_end(case).model_dump(mode="json")
    # what each side's records are read with (a first-wave frequency read otherwise is
    # another number), recorded so that a later lever is judged against these runs alike
    reading = {"fixed": cfg.effective_index_settings(case), "settled": cfg.effective_index_settings(lever_case)}
    if args.baseline_json:
        # checked before the lever's runs start, which take hours on the study's bench
        base = recorded_baseline(read_parts(args.baseline_json), str(args.case), args.sets,
                                 range(args.first_seed, args.first_seed + args.seeds), baseline_parameters,
                                 reading["settled"])
        reading["fixed"] = base["index_settings"]
        base_dir = None
        lever = noise_study(args.case, args.seeds, args.first_seed, lever_sets, args.workdir / "settled", args.jobs)
    else:
        base_dir = args.baseline_workdir or args.workdir / "fixed"
        base_case = fixed_fill_case(args.case, base_dir)
        step = args.interleave or args.seeds
        for n in [*range(step, args.seeds, step), args.seeds]:
            if args.interleave:
                lever = noise_study(args.case, n, args.first_seed, lever_sets, args.workdir / "settled", args.jobs)
            base = noise_study(base_case, n, args.first_seed, args.sets, base_dir, args.jobs)
        if not args.interleave:
            lever = noise_study(args.case, args.seeds, args.first_seed, lever_sets, args.workdir / "settled",
                                args.jobs)
    fixed = max(1, round(case.protocol.fill_duration / cfg.fill_time_step(case)))
    steps = {"fixed": steps_summary(fill_steps(base, fixed)) if base_dir else base["fill_steps"],
             "settled": steps_summary(fill_steps(lever, fixed))}
    saved = (1 - steps["settled"]["mean"] / steps["fixed"]["mean"]
             if steps["fixed"].get("n") and steps["settled"].get("n") else None)
    emit({"benchmark": "fillend", "case": str(args.case), "seeds": args.seeds, "first_seed": args.first_seed,
          "set": args.sets, "lever": lever_sets,
          "baseline_workdir": str(base_dir) if base_dir else None,
          "baseline_json": [str(p) for p in args.baseline_json] or None,
          "baseline_parameters": baseline_parameters, "index_settings": reading,
          "fill_steps": steps, "fill_steps_saved": saved,
          **compare(base, lever),
          # each seed's values, so that a later part on other seeds can be pooled with this
          # one (bench/pool.py) and its runs checked after their working directory is gone
          "runs": {"fixed": seed_values(base), "settled": seed_values(lever)}})


if __name__ == "__main__":
    main()
