"""Wave-side settings judged on the same packings: rerun only the excited wave run of every
finished case of an `asdem noise` study with changed wave settings (the excitation's
amplitude, frequency or shape, the wave step, the record), from each case's own compressed
packing.

    python bench/rewave.py SOURCE_WORKDIR --set excitation.amplitude=3e-6 [--set ...]
        [--workdir runs/rewave-NAME] [--jobs N]

The packing is kept, so the comparison is run by run, seed by seed (bench/ensemble.py's
run-by-run test and its ensemble test are both printed, and ``paired``: each index's mean
change seed by seed with its 95 % CI). An override that would change the
packing deck is refused: that is another realisation and needs `asdem noise` and the
ensemble test instead. The one exception is the damping (``--damping``): a restitution
(``soil.restitution``, ``contacts.soil_steel.restitution``, ``contacts.soil_pzt.restitution``)
sets only a force proportional to the contacts' relative speed, nothing in a soil at rest,
so the kept packing is the same state under the new damping and only the waves see it (as a
campaign with ``reuse_packings = "compressed"`` does). Its case directories keep the
source's packing files; their case.json holds the new restitution. The reference run is
reused when its deck is unchanged (it does not depend on the excitation). Each case lands
in WORKDIR/cases/ID as a normal case directory; finished ones are reused when their run key
(decks, meshes, ranks, LIGGGHTS build) is the same, and run again otherwise. JSON on stdout:
the source's and the new values per seed, their summaries and the tests.
"""

from __future__ import annotations

import concurrent.futures as futures
import os
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import REPO, arg_parser, emit  # noqa: E402
from ensemble import WAVES_RERUN, compare, ranks_of, read_again  # noqa: E402

from orchestrator import config as cfg  # noqa: E402
from orchestrator import launch  # noqa: E402
from orchestrator.casedir import read_case_json, read_run_record, write_case_dir, write_run_record  # noqa: E402
from orchestrator.errors import OutputError  # noqa: E402
from orchestrator.models import RunRecord  # noqa: E402
from orchestrator.noise import summarize  # noqa: E402
from orchestrator.render import render_case  # noqa: E402

INDICES = ("velocity_threshold", "dominant_frequency", "whole_record_frequency", "plate_stress")
#: what a new case takes from its source: the compressed packing and its reports
FROM_SOURCE = ("packing.restart", "log.packing", "packing_report.json")


#: the fields --damping may change on a kept packing: forces proportional to the contacts'
#: relative speed, none in a soil at rest
DAMPING_FIELDS = ("soil.restitution", "contacts.soil_steel.restitution", "contacts.soil_pzt.restitution")


def source_ranks(source: Path, meta: dict) -> int:
    """The ranks a source case ran on (bench/ensemble.ranks_of), or a refusal naming it."""
    try:
        return ranks_of(meta, source / "case.json")
    except OutputError as exc:
        raise SystemExit(str(exc)) from None


def kept_run_key(directory: Path) -> str | None:
    """The run key in a case directory's case.json; None when it has none or none is readable."""
    try:
        return read_case_json(directory).get("run_key")
    except OutputError:
        return None


def rewave(source: Path, sets: list[str], out: Path, build: str | None, damping: bool = False) -> dict:
    """One source case with ``sets``: its new case directory run from the source's packing.
    ``build`` is the LIGGGHTS version line, part of the new case's run key as for any run."""
    meta = read_case_json(source)
    # the waves on the ranks the packing ran on, as the source's own wave runs were; the new
    # case.json says so (its parameters hold no execution settings: without the source's,
    # it recorded 1 rank and its costs came out halved)
    ranks = source_ranks(source, meta)
    data = cfg.apply_overrides(cfg.trim_dump(meta["parameters"]), sets)
    if isinstance(meta.get("execution"), dict):
        data["execution"] = meta["execution"]
    case = cfg.case_from_dict(data, f"{source.name} with {' '.join(sets)}")
    deck = render_case(case, ranks=ranks, build=build)
    if not damping and deck.files["in.packing"] != (source / "in.packing").read_text():
        raise SystemExit(f"{' '.join(sets)} changes the packing deck of {source}: not a wave-side setting "
                         "(run `asdem noise` with it and bench/ensemble.py's ensemble test instead; "
                         "a restitution may be rerun on the kept packing with --damping)")
    directory = out / "cases" / deck.case_id
    record = read_run_record(directory)
    # a finished rerun is reused only for the same run key (decks, meshes, ranks, LIGGGHTS
    # build), as a campaign reuses its results: another template or build is run again
    if record is None or not record.ok or kept_run_key(directory) != deck.run_key:
        write_case_dir(deck, directory)
        for name in FROM_SOURCE:
            if (source / name).exists():
                shutil.copy2(source / name, directory / name)
        stages, start = [], time.monotonic()
        reference_kept = deck.files["in.wave_reference"] == (source / "in.wave_reference").read_text()
        if reference_kept:
            shutil.copy2(source / "recv_reference.txt", directory / "recv_reference.txt")
        for wave in ([] if reference_kept else ["in.wave_reference"]) + ["in.wave_excited"]:
            result, _ = launch.run_stage(directory, wave, 3600.0, ranks, "mpirun")
            stages.append(result)
            if result.returncode != 0:
                break
        ok = all(s.returncode == 0 for s in stages)
        source_record = read_run_record(source)
        record = RunRecord(case_id=deck.case_id, status="ok" if ok else "failed",
                           reason=WAVES_RERUN if ok else "a wave run failed",
                           wall_time=time.monotonic() - start, returncode=stages[-1].returncode,
                           stages=stages, packing=source_record.packing if source_record else {})
        write_run_record(directory, record)
    status, values = read_again(directory, record)
    return {"seed": int(meta["parameters"]["particles"]["seed"]), "case_id": deck.case_id, "status": status,
            "wall_time": record.wall_time, "values": values}


def paired_change(base_runs: list[dict], new_runs: list[dict], index: str) -> dict:
    """The change of ``index`` seed by seed on the same packings: each seed's new / source
    - 1 (in %) is one measurement; their mean with its 95 % t interval (pure)."""
    source = {r["seed"]: r for r in base_runs if r["status"] == "ok"}
    changes = {r["seed"]: 100 * (r["values"][index] / source[r["seed"]]["values"][index] - 1.0)
               for r in new_runs if r["status"] == "ok" and r["seed"] in source
               and r["values"].get(index) and source[r["seed"]]["values"].get(index)}
    stats = summarize(list(changes.values()))
    return {"seeds": stats["n"], "mean_pct": stats["mean"], "ci_pct": stats["ci"],
            "each_pct": dict(sorted(changes.items()))}


def as_study(runs: list[dict]) -> dict:
    ok = [r for r in runs if r["status"] == "ok"]
    return {"seeds": sorted(r["seed"] for r in runs), "runs": runs,
            "summary": {k: summarize([r["values"][k] for r in ok]) for k in INDICES}}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("source", type=Path, help="an `asdem noise` workdir (its cases/ID directories)")
    ap.add_argument("--set", dest="sets", action="append", required=True, metavar="NAME=VALUE")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--jobs", type=int, default=None, help="cases at a time (default: cores / ranks per case)")
    ap.add_argument("--damping", action="store_true",
                    help=f"the overrides are restitutions ({', '.join(DAMPING_FIELDS)}): rerun both wave runs "
                         "on the kept packing with them")
    args = ap.parse_args()
    if args.damping:
        other = [s for s in args.sets if s.partition("=")[0].strip() not in DAMPING_FIELDS]
        if other:
            raise SystemExit(f"--damping takes only {', '.join(DAMPING_FIELDS)}; not {', '.join(other)}")
    sources = []
    for d in sorted((args.source / "cases").iterdir()):
        record = read_run_record(d)
        if record is not None and record.ok and (d / "packing.restart").exists():
            sources.append((d, record))
    if not sources:
        raise SystemExit(f"{args.source}: no finished case with its packing.restart under cases/")
    out = args.workdir or REPO / "runs" / f"rewave-{args.source.name}"
    ranks = source_ranks(sources[0][0], read_case_json(sources[0][0]))
    jobs = args.jobs or max(1, (os.cpu_count() or 1) // ranks)
    base_runs = []
    for d, record in sources:
        status, values = read_again(d, record)
        base_runs.append({"seed": int(read_case_json(d)["parameters"]["particles"]["seed"]), "case_id": d.name,
                          "status": status, "wall_time": record.wall_time, "values": values})
    build = launch.liggghts_version()
    with futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        new_runs = list(pool.map(lambda s: rewave(s[0], args.sets, out, build, args.damping), sources))
    base, new = as_study(base_runs), as_study(new_runs)
    emit({"benchmark": "rewave", "source": str(args.source), "set": args.sets, "damping": args.damping,
          "workdir": str(out),
          "source_summary": base["summary"], "summary": new["summary"],
          "paired": {k: paired_change(base_runs, new_runs, k) for k in INDICES},
          **compare(base, new, list(INDICES)), "runs": {"source": base_runs, "new": new_runs}})


if __name__ == "__main__":
    main()
